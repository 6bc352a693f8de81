# Figure 2's PPO on QuadX-Waypoints, on the JAX twin (oc_jax/envs/quadx.py): exactly the settings of
# configs/ppo_quadx_waypoints.yaml (host PyFlyt, one env, rollout 2048, 32 minibatches of 64, 10 epochs,
# lr 3e-4 annealed, GAE(0.95), clip 0.2, normalisation), 16 seeds vmapped in one program:
#   oc-jax train --config configs/ppo_quadx_twin.yaml
env: quadx_waypoints
algo: ppo
num_options: 1
total_steps: 1500000
num_envs: 1
horizon: 2048
update_epochs: 10
num_minibatches: 32
hidden_sizes: [64, 64]
activation: tanh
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
iters_per_chunk: 5
checkpoint_every: 1
seed: 0
num_seeds: 16
