# Figure 2, our PPO on QuadX-Waypoints, --small (a 2-core CPU): the twin, 2 seeds x 300k steps.
config: ppo_quadx_twin
set:
  total_steps: 300000
seeds: 2
