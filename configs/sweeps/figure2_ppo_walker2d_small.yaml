# Figure 2, our PPO on Walker2d-v5, --small (a 2-core CPU): 2 seeds x 50k steps.
config: ppo_walker2d
set:
  total_steps: 50000
seeds: 2
