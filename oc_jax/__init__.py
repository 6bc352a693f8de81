"""oc-jax: Option-Critic with intra-option PPO, end-to-end in JAX (MJX envs on device).

Importing the package has no side effects, but one: it installs oc_jax.quiet's import filter (it
drops MJX's "Failed to import warp" lines and keeps MuJoCo's log off the terminal and out of the
current folder, nothing else). It is installed here, before any module of the package runs, because
which module first imports mujoco (through brax, flax's neighbours, an env) is not a choice any
one module can guard: here every first import, of any module, comes after it. The command line
(`oc-jax`, oc_jax/cli.py) and the trainers' entry points (`oc_jax.run.runner.run`,
`oc_jax.run.sweep.run_sweep`) call `oc_jax.quiet.configure_runtime()` when they start: the XLA:CPU
flags (the scheduler, the AVX2 instruction-set cap) and the import noise filter (see there). A
program that calls `oc_jax.core.train.make_train` directly on a CPU calls it first.
"""

from oc_jax.quiet import install_import_filter

install_import_filter()  # standard library only: nothing else is imported with it

__version__ = "0.1.0"
