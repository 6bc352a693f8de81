# Figure 1, InvertedPendulum-v5, --small (a 2-core CPU): the paper's setting (configs/inverted_pendulum.yaml:
# lr 1e-4, epsilon 0.15, T = 5000 = 8 envs x 625; physics auto = MuJoCo's C engine on a CPU) but 2 seeds
# and 150k steps instead of 16 and 500k: the first 30 % of the curves, where the option counts part.
config: inverted_pendulum
set:
  total_steps: 150000
options: [1, 2, 4]
seeds: 2
