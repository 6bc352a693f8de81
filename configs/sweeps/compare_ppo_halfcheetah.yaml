# The options-against-PPO comparison at full size on the CPU (docs/options.md, "The full-size
# comparison"): our PPO (configs/ppo_halfcheetah.yaml as shipped) on HalfCheetah-v5, 16 seeds x 1M env steps (488 updates
# of 2048: 999,424 steps) in one program, MuJoCo's C engine on a CPU (physics: auto), the config's
# own layout (8 envs x 256). Each cell has the config and key of
#   oc-jax train --config ppo_halfcheetah --set seed=S
#   oc-jax sweep compare_ppo_halfcheetah --out runs/compare/HalfCheetah-v5/ppo
config: ppo_halfcheetah
seeds: 16
