# The built-in default (what `oc-jax train` runs with no --config): a small CPU run that learns
# MJX InvertedPendulum with 2 options in about a minute of training on 2 cores.
env: inverted_pendulum
num_options: 2
total_steps: 150000
num_envs: 8
horizon: 2048
update_epochs: 10
num_minibatches: 32
lr: 0.0003
epsilon: 0.15
