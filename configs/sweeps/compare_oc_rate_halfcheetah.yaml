# A follow-up to the full-size comparison on the CPU (docs/options.md, "The full-size comparison"):
# on HalfCheetah-v5, whose episodes never end early, the selected option agent (compare_oc_halfcheetah)
# collapsed (the used option runs for hundreds of steps, options distinct in few seeds). This is that
# agent with the termination-remedy search's rate prior added: beta_target_duration 10 at weight 1,
# the value that search ran (it kept the options distinct in every seed on Hopper-v5 and Walker2d-v5,
# at lower returns than eta 0 alone). It is not a pick of the search's rule, and the shipped
# oc_mujoco does not carry it. 16 seeds x 1M env steps (488 updates of 2048: 999,424 steps) in one
# program, MuJoCo's C engine on a CPU (physics: auto), the option diagnostics on. Each cell has the
# config and key of
#   oc-jax train --config oc_mujoco --set env=HalfCheetah-v5 physics=auto episode_length=1000 diagnostics=true beta_target_duration=10 beta_reg_coef=1 seed=S
#   oc-jax sweep compare_oc_rate_halfcheetah --out runs/compare/HalfCheetah-v5/oc_rate
config: oc_mujoco
set:
  env: HalfCheetah-v5
  physics: auto
  episode_length: 1000
  num_options: 2
  diagnostics: true
  beta_target_duration: 10.0
  beta_reg_coef: 1.0
seeds: 16
