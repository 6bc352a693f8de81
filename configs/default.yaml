# The built-in default (what `oc-jax train` runs with no --config): a small CPU run, 2 options on
# Gymnasium's InvertedPendulum-v5 (physics: auto = MuJoCo's C engine on a CPU, MJX on a GPU).
# brax's port of the task: --set env=inverted_pendulum
env: InvertedPendulum-v5
physics: auto
num_options: 2
total_steps: 150000
num_envs: 8
horizon: 2048
update_epochs: 10
num_minibatches: 32
lr: 0.0003
epsilon: 0.15
