"""The shell: the host loop that drives compiled chunks, its drivers, checkpoints, sharding, sweeps.

Nothing here is traced; it owns run folders, progress, signals, checkpoint cadence and summaries,
and calls the pure core (`oc_jax.core`) for everything that is computed.
"""
