# Figure 1, InvertedPendulum-v5, full size: the paper's setting from configs/inverted_pendulum.yaml
# (500k steps, lr 1e-4, epsilon 0.15, horizon T = 5000 = 8 envs x 625 steps, the config's own
# layout) for 1/2/4 options x 16 seeds, packed into one program (num_options traced). Each cell has
# the config and key of  oc-jax train --config inverted_pendulum --set num_options=K seed=S.
# On a GPU (MJX) the GPU runs pass --set num_envs=100 (100 x 50: 12x fewer sequential env steps,
# the same 5000 samples per update; experiments/gpu/sweep_bench.sh), a program of its own.
config: inverted_pendulum
options: [1, 2, 4]
seeds: 16
