"""`make_env(name)`: the one place that maps env names to constructors, with the standard wrappers.

Known names: brax MJX ports (`inverted_pendulum`, `walker2d`) and the probe envs used by tests
(`probe_constant`, `probe_counter`). An unknown name is a `UnknownEnvError` listing the known ones.
"""

from __future__ import annotations

from typing import Callable

from oc_jax.envs.base import Env, wrap


class UnknownEnvError(ValueError):
    pass


def _brax(name: str) -> Callable[[], Env]:
    def make() -> Env:
        from oc_jax.envs.mjx import BraxMJXEnv

        return BraxMJXEnv(name)

    return make


def _probe_constant() -> Env:
    from oc_jax.envs.probe import ConstantRewardEnv

    return ConstantRewardEnv()


def _probe_counter() -> Env:
    from oc_jax.envs.probe import CounterEnv

    return CounterEnv()


_REGISTRY: dict[str, Callable[[], Env]] = {
    "inverted_pendulum": _brax("inverted_pendulum"),
    "walker2d": _brax("walker2d"),
    "probe_constant": _probe_constant,
    "probe_counter": _probe_counter,
}


def known_envs() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def make_env(name: str, episode_length: int = 1000) -> Env:
    """Build env `name` wrapped with TimeLimit(episode_length) -> fresh AutoReset -> EpisodeStats."""
    if name not in _REGISTRY:
        raise UnknownEnvError(f"unknown env '{name}': known envs are {', '.join(known_envs())}")
    return wrap(_REGISTRY[name](), episode_length)
