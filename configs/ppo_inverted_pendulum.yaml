# Our PPO baseline (algo: ppo = the one-option agent with no termination network), with the
# CleanRL / SB3 MuJoCo defaults: rollout 2048, 32 minibatches of 64, 10 epochs, lr 3e-4 annealed,
# GAE(0.95), clip 0.2 (policy and value), vf_coef 0.5, one global grad-norm clip of 0.5,
# observation and reward normalisation, advantage standardisation, 64x64 tanh, orthogonal init,
# state-independent log-std. CleanRL steps 1 env x 2048; MJX steps 8 envs x 256 (same batch).
# init_log_std = log(1/3): brax's pendulum takes actions in [-1, 1] and rescales them to the motor's
# [-3, 3], so SB3's initial std of 1 on gymnasium's [-3, 3] action space is 1/3 here (std 1 here
# is std 3 there: about a third of the samples clipped, episodes of ~5 steps at the start).
# docs/options.md ("The PPO baseline") has the measurements.
#   oc-jax train --config configs/ppo_inverted_pendulum.yaml --seeds 4
env: InvertedPendulum-v5
physics: auto       # native (MuJoCo C) on a CPU, mjx on a GPU; the brax port: env: inverted_pendulum
algo: ppo
num_options: 1
total_steps: 500000
num_envs: 8
horizon: 2048
update_epochs: 10
num_minibatches: 32
hidden_sizes: [64, 64]
activation: tanh
episode_length: 1000
init_log_std: -1.0986  # log(1/3)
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
