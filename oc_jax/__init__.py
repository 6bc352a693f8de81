"""oc-jax: Option-Critic with intra-option PPO, end-to-end in JAX (MJX envs on device).

Importing the package has no side effects, but one: the MJX env modules install oc_jax.quiet's
import filter (it drops MJX's "Failed to import warp" lines, nothing else). The command line
(`oc-jax`, oc_jax/cli.py) and the trainers' entry points (`oc_jax.run.runner.run`,
`oc_jax.run.sweep.run_sweep`) call `oc_jax.quiet.configure_runtime()` when they start: the XLA:CPU
flags (the scheduler, the AVX2 instruction-set cap) and the import noise filter (see there). A
program that calls `oc_jax.core.train.make_train` directly on a CPU calls it first.
"""

__version__ = "0.1.0"
