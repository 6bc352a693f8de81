base:
  env: inverted_pendulum
  num_options: 2
  total_steps: 300000
  num_envs: 8
  horizon: 5000
  update_epochs: 10
  num_minibatches: 50
  hidden_sizes:
  - 64
  - 64
  activation: tanh
  episode_length: 1000
  init_log_std: 0.0
  iters_per_chunk: 5
  algo: oc
  option_policy: epsilon_greedy
  advantage: one_step
  reset_pool: false
  max_options: null
  lr: 0.0001
  epsilon: 0.15
  eta: 0.01
  deliberation_cost: 0.0
  clip_eps: 0.2
  gamma: 0.99
  ent_coef: 0.0
  max_grad_norm: 0.5
  gae_lambda: 0.95
  vf_coef: 1.0
  option_ent_coef: 0.01
  normalize_obs: false
  normalize_reward: false
  normalize_advantage: false
  clip_value_loss: false
  global_grad_clip: false
  anneal_lr: false
  seed: 0
  num_seeds: 1
  tensorboard: false
  checkpoint_every: 10
  devices: all
  host_vector: sync
  host_step_timeout: 60.0
grid:
  num_options:
  - 1
  - 2
  - 4
seeds:
- 0
- 1
- 2
