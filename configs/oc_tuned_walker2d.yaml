# The option agent with every PPO technique and the paper's epsilon-greedy policy over options: the
# best option config of the Walker2d ablation (experiments/results/ablation_walker2d_h100: 2993 vs
# PPO 2617 at 1M steps, 5 seeds, H100). 2 options, option-aware GAE, termination gradient with eta,
# PPO's normalisers, value clipping, global grad clip and lr annealing at the PPO batch shape.
# (The ablation ran 256 envs x 8 steps per seed on the GPU; this file keeps 8 x 256, the same horizon.)
#   oc-jax train --config configs/oc_tuned_walker2d.yaml --seeds 4
env: walker2d
algo: oc
num_options: 2
option_policy: epsilon_greedy
epsilon: 0.15
eta: 0.01
deliberation_cost: 0.0
total_steps: 1000000
num_envs: 8
horizon: 2048
update_epochs: 10
num_minibatches: 32
hidden_sizes: [64, 64]
activation: tanh
episode_length: 1000
advantage: gae
gae_lambda: 0.95
gamma: 0.99
lr: 0.0003
anneal_lr: true
clip_eps: 0.2
clip_value_loss: true
vf_coef: 0.5
ent_coef: 0.0
max_grad_norm: 0.5
global_grad_clip: true
normalize_obs: true
normalize_reward: true
normalize_advantage: true
iters_per_chunk: 4
