base:
  env: Walker2d-v5
  num_options: 2
  total_steps: 299008
  num_envs: 8
  horizon: 2048
  update_epochs: 10
  num_minibatches: 32
  hidden_sizes:
  - 64
  - 64
  activation: tanh
  episode_length: 1000
  init_log_std: 0.0
  iters_per_chunk: 4
  algo: oc
  option_policy: softmax
  advantage: gae
  reset_pool: false
  max_options: null
  physics: auto
  interest: false
  diagnostics: true
  lr: 0.0003
  epsilon: 0.15
  eta: 0.1
  deliberation_cost: 0.0
  clip_eps: 0.2
  gamma: 0.99
  ent_coef: 0.0
  max_grad_norm: 0.5
  gae_lambda: 0.95
  vf_coef: 0.5
  option_ent_coef: 0.1
  option_ent_floor: 0.4
  option_ent_floor_coef: 1.0
  diversity_coef: 0.0
  beta_floor: 0.0
  beta_target_duration: 0.0
  beta_reg_coef: 1.0
  normalize_obs: true
  normalize_reward: true
  normalize_advantage: true
  clip_value_loss: true
  global_grad_clip: true
  anneal_lr: true
  anneal_eta: false
  seed: 0
  num_seeds: 1
  tensorboard: false
  checkpoint_every: 10
  devices: all
  host_vector: sync
  host_step_timeout: 60.0
grid:
  eta:
  - 0.1
  - 0.0
  beta_target_duration:
  - 0.0
  - 10.0
  beta_floor:
  - 0.0
  - 0.05
seeds:
- 0
- 1
- 2
- 3
- 4
- 5
- 6
- 7
