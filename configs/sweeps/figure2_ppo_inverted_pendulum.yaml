# Figure 2, our PPO (algo: ppo, configs/ppo_inverted_pendulum.yaml) on InvertedPendulum-v5, full
# size: 500k steps x 16 seeds in one program, horizon 2048 = 64 envs x 32 (the config: 8 x 256;
# fewer sequential steps on a GPU, the same 2048 samples per update). With 64 envs no episode of
# >= 950 steps can end before ~61k env steps per seed, so "first >= 950" is floored there
# (docs/options.md, "The PPO baseline").
config: ppo_inverted_pendulum
set:
  total_steps: 500000
  num_envs: 64
seeds: 16
