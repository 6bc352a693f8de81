# Paper setting (section 3): PyFlyt QuadX-Waypoints (v4, flattened with FlattenWaypointEnv(context_length=2)),
# 1.5M steps, lr 1e-4, epsilon 0.15, horizon 5000; 1 and 2 options. Host-stepped (PyBullet on the CPU):
#   pip install pybullet==3.2.7 numba pettingzoo pyyaml && pip install --no-deps pyflyt==0.29.0
#   oc-jax train --config configs/quadx_waypoints.yaml                   # 2 options
#   oc-jax train --config configs/quadx_waypoints.yaml --set num_options=1
# The env keeps its own limits (truncation after 300 steps or all 4 targets reached), so
# episode_length is not used. One seed per run (num_seeds must be 1; pick seeds with --set seed=N).
env: pyflyt:QuadX-Waypoints-v4
num_options: 2
total_steps: 1500000
num_envs: 1          # 2 sync envs gave no speed-up on 2 cores (the learner shares the CPU)
horizon: 5000
update_epochs: 10
num_minibatches: 50  # minibatch of 100, as the MJX configs
hidden_sizes: [64, 64]
activation: tanh
lr: 0.0001
epsilon: 0.15
eta: 0.01
deliberation_cost: 0.0
clip_eps: 0.2
gamma: 0.99
ent_coef: 0.0
max_grad_norm: 0.5
seed: 0
num_seeds: 1
