# Figure 2, our PPO (algo: ppo, configs/ppo_walker2d.yaml) on MJX Walker2d, full size: 500k steps x 16
# seeds in one program, T = 250 envs x 20 as in figure1_walker2d.yaml.
config: configs/ppo_walker2d.yaml
set:
  total_steps: 500000
  num_envs: 250
seeds: 16
