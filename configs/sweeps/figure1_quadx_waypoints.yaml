# Figure 1, QuadX-Waypoints, full size (a GPU): the paper's setting (configs/quadx_twin.yaml: 1.5M
# steps, lr 1e-4, epsilon 0.15, T = 5000) on the JAX twin of PyFlyt's env, 1 and 2 options x 16 seeds,
# one program per option count. T = 100 envs x 50 steps (the CPU config: 8 x 625), as the pendulum's
# full spec. The host PyFlyt setting stays configs/quadx_waypoints.yaml (one seed per run; drawn beside
# with figures.py --runs quadx_waypoints=DIR).
config: quadx_twin
set:
  num_envs: 100
options: [1, 2]
seeds: 16
