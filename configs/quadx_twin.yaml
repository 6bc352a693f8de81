# Paper setting (section 3) for QuadX-Waypoints on the JAX twin of PyFlyt's env (oc_jax/envs/quadx.py,
# docs/quadx.md): 1.5M steps, lr 1e-4, epsilon 0.15, horizon 5000; 1 and 2 options, 16 seeds vmapped.
#   oc-jax train --config configs/quadx_twin.yaml                   # 2 options
#   oc-jax train --config configs/quadx_twin.yaml --set num_options=1
# The twin ends episodes itself as PyFlyt does (truncation on step 302 or when all 4 targets are
# reached), so episode_length (the outer TimeLimit) never binds. Observations and actions are the
# host path's (configs/quadx_waypoints.yaml), so a policy trained here runs on pyflyt:QuadX-Waypoints-v4
# (oc-jax eval RUN --env pyflyt:QuadX-Waypoints-v4).
env: quadx_waypoints
num_options: 2
total_steps: 1500000
num_envs: 8          # horizon = num_envs x rollout length (8 x 625), as the MJX paper configs
horizon: 5000
update_epochs: 10
num_minibatches: 50  # minibatch of 100, as the MJX configs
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
seed: 0
num_seeds: 16
