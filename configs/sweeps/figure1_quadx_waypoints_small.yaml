# Figure 1, QuadX-Waypoints, --small (a 2-core CPU): the paper's setting on the JAX twin
# (configs/quadx_twin.yaml: lr 1e-4, epsilon 0.15, T = 5000 = 8 envs x 625) but 2 seeds and 200k of
# the 1.5M steps.
config: quadx_twin
set:
  total_steps: 200000
options: [1, 2]
seeds: 2
