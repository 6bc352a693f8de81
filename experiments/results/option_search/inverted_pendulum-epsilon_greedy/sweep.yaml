base:
  env: inverted_pendulum
  num_options: 2
  total_steps: 60000
  num_envs: 8
  horizon: 2048
  update_epochs: 10
  num_minibatches: 32
  hidden_sizes:
  - 64
  - 64
  activation: tanh
  episode_length: 1000
  init_log_std: -1.0986
  iters_per_chunk: 4
  algo: oc
  option_policy: epsilon_greedy
  advantage: gae
  reset_pool: false
  lr: 0.0003
  epsilon: 0.15
  eta: 0.01
  deliberation_cost: 0.0
  clip_eps: 0.2
  gamma: 0.99
  ent_coef: 0.0
  max_grad_norm: 0.5
  gae_lambda: 0.95
  vf_coef: 0.5
  option_ent_coef: 0.01
  normalize_obs: true
  normalize_reward: true
  normalize_advantage: true
  clip_value_loss: true
  global_grad_clip: true
  anneal_lr: true
  seed: 0
  num_seeds: 1
  tensorboard: false
  checkpoint_every: 10
  devices: all
  host_vector: sync
  host_step_timeout: 60.0
grid:
  deliberation_cost:
  - 0.0
  - 0.01
  - 0.1
  eta:
  - 0.01
  - 0.1
seeds:
- 0
- 1
- 2
