# Figure 2, our PPO (algo: ppo, configs/ppo_inverted_pendulum.yaml) on MJX InvertedPendulum, full
# size: 500k steps x 16 seeds in one program, T = 100 envs x 50 as in figure1_inverted_pendulum.yaml.
config: configs/ppo_inverted_pendulum.yaml
set:
  total_steps: 500000
  num_envs: 100
seeds: 16
