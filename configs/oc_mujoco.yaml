# The recommended option agent for the MJX MuJoCo tasks (walker2d, hopper, halfcheetah, ant,
# inverted_pendulum; set env per task): PPO's machinery (option-aware GAE(0.95), observation and
# reward normalisation, advantage standardisation, clipped value loss, one global grad-norm clip,
# lr annealed from 3e-4) at PPO's update shape (horizon 2048, 10 epochs x 32 minibatches of 64),
# with the option-specific keys chosen by the search in docs/options.md ("The option-agent search",
# experiments/studies/option_search.py). Task-specific keys that the PPO config of a task sets
# (init_log_std on inverted_pendulum) are copied from configs/ppo_<task>.yaml by
# experiments/studies/options_vs_ppo.py. The termination-remedy search (docs/options.md, "The
# termination-remedy search") picked eta 0 with the entropy floor option_ent_floor 0.4 (the
# expected-gradient form of DAC's high-level update: no termination margin, so the used option's
# beta is not pushed down by eta).
#   oc-jax train --config configs/oc_mujoco.yaml --set env=hopper --seeds 4
env: walker2d
algo: oc
num_options: 2
option_policy: softmax  # the search's pick (docs/options.md), as are eta and option_ent_coef
epsilon: 0.15
eta: 0.0  # the termination-remedy search's pick (was 0.1)
deliberation_cost: 0.0  # the search's pick
option_ent_coef: 0.1
total_steps: 1000000
num_envs: 8
horizon: 2048
update_epochs: 10
num_minibatches: 32
hidden_sizes: [64, 64]
activation: tanh
episode_length: 1000
advantage: gae
gae_lambda: 0.95
gamma: 0.99
lr: 0.0003
anneal_lr: true
clip_eps: 0.2
clip_value_loss: true
vf_coef: 0.5
ent_coef: 0.0
max_grad_norm: 0.5
global_grad_clip: true
normalize_obs: true
normalize_reward: true
normalize_advantage: true
iters_per_chunk: 4
# the termination-remedy search's pick (docs/options.md)
option_ent_floor: 0.4
