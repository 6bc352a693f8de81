"""Environments: the `Env`/`EnvState` interface, wrappers, MJX ports, probe envs and `make_env`.

The names below are loaded on first use (PEP 562), so that `oc_jax.envs.host_pool` -- imported by every
spawned host-env worker process -- does not import JAX.
"""

import importlib

_EXPORTS = {"AutoReset": "base", "Env": "base", "EnvState": "base", "EpisodeStats": "base",
            "TimeLimit": "base", "Wrapper": "base", "wrap": "base",
            "UnknownEnvError": "registry", "known_envs": "registry", "make_env": "registry"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"oc_jax.envs.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'oc_jax.envs' has no attribute {name!r}")
