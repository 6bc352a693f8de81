# Figure 1, InvertedPendulum, --small (a 2-core CPU): the paper's setting (configs/inverted_pendulum.yaml:
# lr 1e-4, epsilon 0.15, T = 5000 = 8 envs x 625) but 3 seeds and 300k steps instead of 16 and 500k
# (1 and 2 options reach the maximum of 1000 by ~130-185k steps at this setting).
config: inverted_pendulum
set:
  total_steps: 300000
options: [1, 2, 4]
seeds: 3
