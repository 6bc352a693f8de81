# Our PPO baseline (algo: ppo = the one-option agent with no termination network), with the
# CleanRL / SB3 MuJoCo defaults: rollout 2048, 32 minibatches of 64, 10 epochs, lr 3e-4 annealed,
# GAE(0.95), clip 0.2 (policy and value), vf_coef 0.5, one global grad-norm clip of 0.5,
# observation and reward normalisation, advantage standardisation, 64x64 tanh, orthogonal init,
# state-independent log-std. CleanRL steps 1 env x 2048; MJX steps 8 envs x 256 (same batch).
#   oc-jax train --config configs/ppo_walker2d.yaml --seeds 4
env: Walker2d-v5
physics: auto       # native (MuJoCo C) on a CPU, mjx on a GPU; the brax port: env: walker2d
algo: ppo
num_options: 1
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
