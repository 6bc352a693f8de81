# The collapse-remedy search on Hopper-v5 (docs/options.md, "The termination-remedy search"): 8 settings x
# 8 seeds x 300k env steps, ONE compiled program (every grid key is traced), MuJoCo's C engine
# (physics: auto on a CPU), the diagnostics on. Base: configs/oc_mujoco.yaml with the entropy floor
# (option_ent_floor 0.4: the earlier remedy search's pick) and every searched or fixed option key
# spelled out here, so that a later change to oc_mujoco's option keys does not change these cells.
# Grid: eta {0.1 (as shipped), 0 (DAC's expected gradient)} x beta_target_duration {0 (off), 10
# steps: the rate prior KL(Bern(mean beta_w) || Bern(1/10)), weight 1} x beta_floor {0 (off), 0.05:
# every option hands the choice back with probability >= 0.05}. The baseline is eta=0.1,
# beta_target_duration=0.0, beta_floor=0.0 (the agent of the committed 8 x 300k comparison).
# Rule, fixed before the runs (experiments/studies/collapse_search.py applies it):
#   per task and setting, the final IQM over the 8 seeds (a seed's final return: its mean
#   5000-step-binned return over the last 10 % of training) divided by the baseline's;
#   a setting is eligible if its options are distinct (>= 2 options each on > 10 % of the steps
#   and mean duration > 5 steps over the last 10 % of updates) in >= 75 % of the seeds (6/8) on
#   BOTH tasks; the eligible setting with the highest normalised IQM averaged over the two tasks
#   wins (ties: more distinct seeds, then the baseline). If none is eligible, the setting with the
#   most distinct seeds over both tasks wins (ties: normalised IQM), and the table says so.
#   oc-jax sweep collapse_search_hopper --out runs/collapse_search/Hopper-v5
#   python -m experiments.studies.collapse_search select runs/collapse_search
config: oc_mujoco
set:
  env: Hopper-v5
  physics: auto
  episode_length: 1000
  init_log_std: 0.0
  num_options: 2
  total_steps: 299008  # 146 updates of 2048 (300k rounded down to whole updates)
  num_envs: 8
  diagnostics: true
  option_policy: softmax
  option_ent_coef: 0.1
  deliberation_cost: 0.0
  diversity_coef: 0.0
  option_ent_floor: 0.4
  option_ent_floor_coef: 1.0
  interest: false
  anneal_eta: false
  beta_reg_coef: 1.0
grid:
  eta: [0.1, 0.0]
  beta_target_duration: [0.0, 10.0]
  beta_floor: [0.0, 0.05]
seeds: 8
