"""The pure core: config, networks, losses, rollout, learner and `make_train`.

Everything here is a pure function over pytrees (jit/vmap/scan-able) and imports nothing from the
shell (`oc_jax.run`, `oc_jax.report`, `oc_jax.cli`); it reads environments only through
`oc_jax.envs`' `Env` interface.
"""
