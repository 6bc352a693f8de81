# Figure 2, our PPO (algo: ppo, configs/ppo_walker2d.yaml) on Walker2d-v5, full size: 500k steps x 16
# seeds in one program, horizon 2048 = 128 envs x 16 (the config: 8 x 256;
# an MJX walker step costs ~20 ms on an H100 whatever the batch).
config: ppo_walker2d
set:
  total_steps: 500000
  num_envs: 128
seeds: 16
