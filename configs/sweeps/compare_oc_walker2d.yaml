# The options-against-PPO comparison at full size on the CPU (docs/options.md, "The full-size
# comparison"): the recommended option agent (configs/oc_mujoco.yaml; docs/options.md says which remedy
# of the search it carries) on Walker2d-v5, 2 options, 16 seeds x 1M env steps (488 updates of 2048: 999,424 steps) in
# one program, MuJoCo's C engine on a CPU (physics: auto), 8 envs x 256 as PPO's config, the
# option diagnostics on. The task keys are those of configs/ppo_walker2d.yaml. Each cell has the config
# and key of
#   oc-jax train --config oc_mujoco --set env=Walker2d-v5 physics=auto episode_length=1000 diagnostics=true seed=S
#   oc-jax sweep compare_oc_walker2d --out runs/compare/Walker2d-v5/oc
config: oc_mujoco
set:
  env: Walker2d-v5
  physics: auto
  episode_length: 1000
  num_options: 2
  diagnostics: true
seeds: 16
