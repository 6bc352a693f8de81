"""`make_env(name)`: the one place that maps env names to constructors, with the standard wrappers.

Known names: brax's MJX ports (`oc_jax.envs.mjx.BRAX_ENVS`: inverted_pendulum,
inverted_double_pendulum, hopper, walker2d, halfcheetah, ant, humanoid, humanoidstandup, reacher,
pusher), `quadx_waypoints` (the JAX twin of PyFlyt's QuadX-Waypoints-v4, oc_jax/envs/quadx.py) and
the probe envs used by tests
(`probe_constant`, `probe_counter`). Host envs (`gym:<id>`, `pyflyt:<id>`, see `is_host_env`) are
stepped by oc_jax/envs/host.py instead and are not built here. An unknown name is a
`UnknownEnvError` listing the known ones.
"""

from __future__ import annotations

from collections.abc import Callable

from oc_jax.envs.base import Env, wrap
from oc_jax.envs.mjx import BRAX_ENVS


class UnknownEnvError(ValueError):
    pass


def _brax(name: str) -> Callable[[], Env]:
    def make() -> Env:
        from oc_jax.envs.mjx import BraxMJXEnv

        return BraxMJXEnv(name)

    return make


def _quadx_waypoints() -> Env:
    from oc_jax.envs.quadx import QuadXWaypoints

    return QuadXWaypoints()


def _probe_constant() -> Env:
    from oc_jax.envs.probe import ConstantRewardEnv

    return ConstantRewardEnv()


def _probe_counter() -> Env:
    from oc_jax.envs.probe import CounterEnv

    return CounterEnv()


_REGISTRY: dict[str, Callable[[], Env]] = {
    **{n: _brax(n) for n in BRAX_ENVS},  # brax itself is imported only when one is built
    "quadx_waypoints": _quadx_waypoints,  # JAX twin of pyflyt:QuadX-Waypoints-v4 (envs/quadx.py)
    "probe_constant": _probe_constant,
    "probe_counter": _probe_counter,
}


HOST_PREFIXES = ("gym:", "pyflyt:")  # host-stepped envs (oc_jax/envs/host.py, oc_jax/run/host_train.py)


def is_host_env(name: str) -> bool:
    """`gym:<gymnasium id>` / `pyflyt:<PyFlyt id>`: stepped on the host, not inside jit."""
    return isinstance(name, str) and name.startswith(HOST_PREFIXES) and len(name.split(":", 1)[1]) > 0


PROBE_ENVS = ("probe_constant", "probe_counter")  # known answers, for tests


def env_sizes(name: str) -> tuple[int, int] | None:
    """(observation size, action size) of a registered device env without an MJX reset or compile
    (brax's from `BRAX_ENVS`; the others are cheap to build); None for a name that is not registered."""
    if name in BRAX_ENVS:
        return BRAX_ENVS[name]
    if name not in _REGISTRY:
        return None
    env = _REGISTRY[name]()
    return int(env.observation_size), int(env.action_size)


def known_envs() -> tuple[str, ...]:
    """Names of the on-device envs (host envs are any `gym:<id>` / `pyflyt:<id>`)."""
    return tuple(_REGISTRY)


def make_env(name: str, episode_length: int = 1000, reset_pool: bool = False) -> Env:
    """Build env `name` wrapped with TimeLimit(episode_length) -> fresh AutoReset -> EpisodeStats
    (`reset_pool`: the auto-reset draws its fresh states once per rollout, `base.AutoReset`)."""
    if is_host_env(name):
        raise UnknownEnvError(f"env '{name}' is a host env: it runs through oc_jax.run.host_train "
                              "(oc-jax train dispatches to it), not make_env")
    if name not in _REGISTRY:
        raise UnknownEnvError(f"unknown env '{name}': known envs are {', '.join(known_envs())}")
    return wrap(_REGISTRY[name](), episode_length, reset_pool)
