# Figure 1, Walker2d-v5, --small (a 2-core CPU): the paper's setting (configs/walker2d.yaml: lr 1e-4,
# epsilon 0.15, T = 5000 = 8 envs x 625) but 2 seeds and 100k steps instead of 16 and 500k: the
# first fifth of the curves (the paper's reach ~200 at 50-100k steps).
config: walker2d
set:
  total_steps: 100000
options: [1, 2, 4]
seeds: 2
