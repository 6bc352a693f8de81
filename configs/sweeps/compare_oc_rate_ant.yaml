# A follow-up to the full-size comparison on the CPU (docs/options.md, "The full-size comparison"):
# on Ant-v5 the selected option agent (compare_oc_ant) ends level with PPO with one option doing
# nearly all the work in every seed. This is that agent with the termination-remedy search's rate
# prior added: beta_target_duration 10 at weight 1, the value that search ran (and the HalfCheetah-v5
# follow-up, compare_oc_rate_halfcheetah). It is not a pick of the search's rule, and the shipped
# oc_mujoco does not carry it. 16 seeds x 1M env steps (488 updates of 2048: 999,424 steps) in one
# program, MuJoCo's C engine on a CPU (physics: auto), the option diagnostics on. Each cell has the
# config and key of
#   oc-jax train --config oc_mujoco --set env=Ant-v5 physics=auto episode_length=1000 diagnostics=true beta_target_duration=10 beta_reg_coef=1 seed=S
#   oc-jax sweep compare_oc_rate_ant --out runs/compare/Ant-v5/oc_rate
config: oc_mujoco
set:
  env: Ant-v5
  physics: auto
  episode_length: 1000
  num_options: 2
  diagnostics: true
  beta_target_duration: 10.0
  beta_reg_coef: 1.0
seeds: 16
