# Figure 2, our PPO on InvertedPendulum-v5, --small (a 2-core CPU): 2 seeds x 150k steps.
config: ppo_inverted_pendulum
set:
  total_steps: 150000
seeds: 2
