# Figure 1, Walker2d, full size (a GPU): the paper's setting from configs/walker2d.yaml (500k steps,
# lr 1e-4, epsilon 0.15, horizon T = 5000) for 1/2/4 options x 16 seeds, packed into one program (num_options traced).
# T = 250 envs x 20 steps: an MJX walker step costs ~20 ms on an H100 whatever the batch, so the
# sequential step count sets the wall time (8 x 625 would take ~20 min per option count).
config: walker2d
set:
  num_envs: 250
options: [1, 2, 4]
seeds: 16
