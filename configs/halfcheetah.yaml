# Option-Critic + intra-option PPO on Gymnasium's HalfCheetah-v5, the paper's section-3 setting (as configs/walker2d.yaml):
# 500k steps, lr 1e-4, epsilon 0.15, horizon 5000. Not tuned for this env.
#   oc-jax train --config halfcheetah --set num_options=4
env: HalfCheetah-v5
physics: auto       # native (MuJoCo C) on a CPU, mjx on a GPU; the brax port: env: halfcheetah
num_options: 2
total_steps: 500000
num_envs: 8          # horizon = num_envs x rollout length (8 x 625)
horizon: 5000
update_epochs: 10
num_minibatches: 50  # minibatch of 100 (the paper does not give K or M; SB3-like values)
hidden_sizes: [64, 64]
activation: tanh
episode_length: 1000
lr: 0.0001
epsilon: 0.15
eta: 0.01
deliberation_cost: 0.0
clip_eps: 0.2
gamma: 0.99
ent_coef: 0.0
max_grad_norm: 0.5
iters_per_chunk: 5
