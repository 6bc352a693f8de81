# Figure 1, InvertedPendulum, full size (a GPU): the paper's setting from configs/inverted_pendulum.yaml
# (500k steps, lr 1e-4, epsilon 0.15, horizon T = 5000) for 1/2/4 options x 16 seeds. One compiled
# program vmaps the 3 option counts x 16 seeds (num_options traced). T = 100 envs x 50 steps: the CPU config's 8 x 625
# needs 12x more sequential env steps, which set the wall time on a GPU; each update still sees 5000
# samples, and the one-step Q_U target does not depend on the rollout length.
#   oc-jax sweep configs/sweeps/figure1_inverted_pendulum.yaml --out runs/fig1-pendulum
config: inverted_pendulum
set:
  num_envs: 100
options: [1, 2, 4]
seeds: 16
