# Figure 2, our PPO on MJX Walker2d, --small (a 2-core CPU): 2 seeds x 50k steps.
config: configs/ppo_walker2d.yaml
set:
  total_steps: 50000
seeds: 2
