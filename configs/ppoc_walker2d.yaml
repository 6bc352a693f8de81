# The option agent with every PPO technique (issue 4's "best option config" candidate): 2 options,
# PPOC-style option-aware GAE and a learned softmax policy over options (entropy bonus 0.01), the
# paper's termination gradient with eta margin, plus PPO's normalisers, value clipping, global
# grad clip and lr annealing, at the PPO baseline's batch shape (configs/ppo_walker2d.yaml).
#   oc-jax train --config configs/ppoc_walker2d.yaml --seeds 4
env: walker2d
algo: oc
num_options: 2
option_policy: softmax
option_ent_coef: 0.01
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
