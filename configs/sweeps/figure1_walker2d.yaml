# Figure 1, Walker2d-v5, full size: the paper's setting from configs/walker2d.yaml (500k steps,
# lr 1e-4, epsilon 0.15, horizon T = 5000 = 8 envs x 625 steps, the config's own layout) for
# 1/2/4 options x 16 seeds, packed into one program (num_options traced). Each cell has the config
# and key of  oc-jax train --config walker2d --set num_options=K seed=S  (its numbers are this
# program's: another batch of seeds rounds differently in the last bits). On a CPU (MuJoCo's C engine) the layout costs nothing: 8 x 625
# and 250 x 20 train at the same env steps/s. On a GPU (MJX) the sequential step count sets the
# wall time, so the GPU runs pass --set num_envs=250 (250 x 20, the same 5000 samples per update;
# experiments/gpu/sweep_bench.sh), a different program whose numbers are its own.
config: walker2d
options: [1, 2, 4]
seeds: 16
