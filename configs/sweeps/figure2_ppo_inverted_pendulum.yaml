# Figure 2, our PPO (algo: ppo, configs/ppo_inverted_pendulum.yaml) on InvertedPendulum-v5, full
# size: 500k steps x 16 seeds in one program, horizon 2048 = 8 envs x 256 (the config's own layout).
# Each cell has the config and key of  oc-jax train --config ppo_inverted_pendulum --set seed=S. On
# a GPU (MJX) the GPU runs pass --set num_envs=64 (64 x 32, the same 2048 samples per update), a
# program of its own.
config: ppo_inverted_pendulum
set:
  total_steps: 500000
seeds: 16
