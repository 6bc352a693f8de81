# gymnasium's MuJoCo InvertedPendulum-v5 (the paper's exact env) stepped on the host through the same
# learner as the MJX path (configs/inverted_pendulum.yaml): 500k steps, lr 1e-4, epsilon 0.15,
# horizon 5000. Actions in [-1, 1] are rescaled to the env's Box ([-3, 3]).
#   oc-jax train --config configs/gym_inverted_pendulum.yaml --set num_options=4
env: gym:InvertedPendulum-v5
num_options: 2
total_steps: 500000
num_envs: 4          # horizon = num_envs x rollout length (4 x 1250)
horizon: 5000
update_epochs: 10
num_minibatches: 50
hidden_sizes: [64, 64]
activation: tanh
episode_length: 1000 # gymnasium TimeLimit (max_episode_steps)
lr: 0.0001
epsilon: 0.15
eta: 0.01
deliberation_cost: 0.0
clip_eps: 0.2
gamma: 0.99
ent_coef: 0.0
max_grad_norm: 0.5
seed: 0
num_seeds: 1
