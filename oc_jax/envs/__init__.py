"""Environments: the `Env`/`EnvState` interface, wrappers, MJX ports, probe envs and `make_env`."""

from oc_jax.envs.base import AutoReset, Env, EnvState, EpisodeStats, TimeLimit, Wrapper, wrap
from oc_jax.envs.registry import UnknownEnvError, known_envs, make_env

__all__ = ["AutoReset", "Env", "EnvState", "EpisodeStats", "TimeLimit", "UnknownEnvError", "Wrapper",
           "known_envs", "make_env", "wrap"]
