"""`make_env(name, physics=...)`: the one place that maps env names to constructors, with the standard
wrappers, and picks the physics engine.

Known names: Gymnasium's v5 MuJoCo tasks under their Gymnasium ids (`oc_jax.envs.tasks.TASKS`:
InvertedPendulum-v5, Walker2d-v5, Hopper-v5, HalfCheetah-v5, Ant-v5, Humanoid-v5), each on two
engines -- `native` (MuJoCo's C engine through a callback, oc_jax/envs/native.py) and `mjx`
(oc_jax/envs/mjx_engine.py) -- chosen by the config field `physics` (`auto`: native when JAX's default
device is a CPU, mjx elsewhere; `resolve_physics`); brax's MJX ports (`oc_jax.envs.brax_ports.BRAX_ENVS`:
inverted_pendulum, inverted_double_pendulum, hopper, walker2d, halfcheetah, ant, humanoid,
humanoidstandup, reacher, pusher; MJX only), `quadx_waypoints` (the JAX twin of PyFlyt's
QuadX-Waypoints-v4, oc_jax/envs/quadx.py) and the probe envs used by tests (`probe_constant`,
`probe_counter`). Host envs (`gym:<id>`, `pyflyt:<id>`, see `is_host_env`) are
stepped by oc_jax/envs/host_pool.py instead and are not built here. An unknown name is a
`UnknownEnvError` listing the known ones.

The config fields `env` and `physics` are checked here (`check_config`: `ENV_CHECKS`, `ENV_RULES`,
`check_physics`), where the names live; oc_jax/core/config.py checks only that they are names, and
the commands call `check_config` before they write anything.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

from oc_jax.core.config import Check, Config, ConfigError, Rule, check_rules, one_of, require
from oc_jax.envs import brax_ports, quadx, tasks
from oc_jax.envs.base import Env, RenderSpec, wrap
from oc_jax.envs.brax_ports import BRAX_ENVS, BraxMJXEnv
from oc_jax.envs.mjx_engine import MJXTaskEnv
from oc_jax.envs.native import NativeEnv
from oc_jax.envs.probe import ConstantRewardEnv, CounterEnv
from oc_jax.envs.quadx import QuadXWaypoints
from oc_jax.envs.tasks import TASK_SIZES, TASKS


class UnknownEnvError(ConfigError):
    """An env name, or a physics engine for it, that this registry does not have (one line; a
    ConfigError, since both are config fields)."""


ENGINES = ("native", "mjx")  # the physics engines of the MuJoCo envs
PHYSICS = ("auto",) + ENGINES  # config field `physics`
# Gymnasium tasks MJX cannot run (checked by tests/test_tasks.py against mjx.put_model)
MJX_LACKS: dict[str, str] = {"Humanoid-v5": "the PGS solver of its model"}


def _brax(name: str) -> Callable[[], Env]:
    def make() -> Env:
        return BraxMJXEnv(name)

    return make


def _quadx_waypoints() -> Env:
    return QuadXWaypoints()


def _probe_constant() -> Env:
    return ConstantRewardEnv()


def _probe_counter() -> Env:
    return CounterEnv()


def _task(name: str, engine: str) -> Env:
    if engine == "native":

        return NativeEnv(TASKS[name])

    return MJXTaskEnv(TASKS[name])


_REGISTRY: dict[str, Callable[[], Env]] = {
    **{n: (lambda n=n: _task(n, "native")) for n in TASKS},  # default engine; see make_env
    **{n: _brax(n) for n in BRAX_ENVS},  # brax itself is imported only when one is built
    "quadx_waypoints": _quadx_waypoints,  # JAX twin of pyflyt:QuadX-Waypoints-v4 (envs/quadx.py)
    "probe_constant": _probe_constant,
    "probe_counter": _probe_counter,
}


HOST_PREFIXES = ("gym:", "pyflyt:")  # host-stepped envs (oc_jax/envs/host_pool.py, oc_jax/run/host_train.py)


def is_host_env(name: str) -> bool:
    """`gym:<gymnasium id>` / `pyflyt:<PyFlyt id>`: stepped on the host, not inside jit."""
    return isinstance(name, str) and name.startswith(HOST_PREFIXES) and len(name.split(":", 1)[1]) > 0


PROBE_ENVS = ("probe_constant", "probe_counter")  # known answers, for tests


def env_engines(name: str) -> tuple[str, ...]:
    """The physics engines env `name` runs on: ("native", "mjx") for a Gymnasium task (less the ones
    it lacks, `MJX_LACKS`), ("mjx",) for a brax port, () for JAX envs, probes and host envs."""
    if name in TASKS:
        return tuple(e for e in ENGINES if not (e == "mjx" and name in MJX_LACKS))
    return ("mjx",) if name in BRAX_ENVS else ()


def check_physics(name: str, physics: str) -> None:
    """`physics` can be asked of env `name` on any device: "auto", or an engine the env has
    (UnknownEnvError, one line, otherwise). Which device runs it is `resolve_physics`'s part."""
    if physics not in PHYSICS:
        raise UnknownEnvError(f"config field 'physics': must be one of {', '.join(PHYSICS)} "
                              f"(got {physics!r})")
    engines = env_engines(name)
    if physics != "auto" and physics not in engines:
        if name in MJX_LACKS and physics == "mjx":
            why = f"MJX lacks {MJX_LACKS[name]}; it runs on physics: native"
        elif engines:
            why = f"it runs on physics: {' / '.join(engines)} (or auto)"
        else:
            why = "it has no choice of physics engine: physics must be auto"
        raise UnknownEnvError(f"config field 'physics': env '{name}' cannot run on physics: "
                              f"{physics} ({why})")


def resolve_physics(name: str, physics: str = "auto", backend: str | None = None) -> str | None:
    """The engine env `name` runs on with `physics` on JAX backend `backend` (default: JAX's default
    backend): auto is native on "cpu" and mjx elsewhere; None for envs without engines. Raises
    UnknownEnvError (one line) for native off the CPU or an engine the env lacks."""
    check_physics(name, physics)
    engines = env_engines(name)
    if not engines:
        return None
    if backend is None:

        backend = jax.default_backend()
    engine = physics
    if physics == "auto":
        engine = "native" if backend == "cpu" and "native" in engines else "mjx"
    if engine == "native" and backend != "cpu":
        raise UnknownEnvError(f"config field 'physics': native (MuJoCo's C engine) runs on a CPU "
                              f"device only, and JAX's default device is {backend}: use physics: "
                              "mjx or auto")
    if engine not in engines:
        raise UnknownEnvError(f"config field 'physics': env '{name}' on {backend} would run on "
                              f"physics: {engine}, which it lacks ({MJX_LACKS.get(name, '')}); it "
                              f"runs on physics: {' / '.join(engines)} only")
    return engine


def env_sizes(name: str) -> tuple[int, int] | None:
    """(observation size, action size) of a registered device env without an MJX reset or compile
    (brax's from `BRAX_ENVS`, the tasks' from `TASK_SIZES`; the others are cheap to build); None
    for a name that is not registered."""
    if name in BRAX_ENVS:
        return BRAX_ENVS[name]
    if name in TASK_SIZES:
        return TASK_SIZES[name]
    if name not in _REGISTRY:
        return None
    env = _REGISTRY[name]()
    return int(env.observation_size), int(env.action_size)


def known_envs() -> tuple[str, ...]:
    """Names of the on-device envs (host envs are any `gym:<id>` / `pyflyt:<id>`)."""
    return tuple(_REGISTRY)


# --- the config fields env and physics -----------------------------------------------------------
def env_allowed() -> str:
    """The values of the config field `env`, as one line: a device env's name, or a host env."""
    return f"one of {', '.join(known_envs())}, or {' / '.join(p + '<id>' for p in HOST_PREFIXES)}"


ENV_CHECKS: dict[str, Check] = {  # the env fields' values, beyond being names (config.py checks that)
    "env": Check(env_allowed(), lambda v: isinstance(v, str) and (v in _REGISTRY or is_host_env(v)),
                 (*TASKS, "quadx_waypoints", "gym:Pendulum-v1", "pyflyt:QuadX-Waypoints-v4", "gym:",
                  "cartpole", "", 1, None)),
    "physics": one_of(*PHYSICS),
}
ENV_RULES: tuple[Rule, ...] = (  # rules between env and physics
    Rule("host_envs_step_their_own_physics", "physics",
         "auto with a host env (gymnasium / PyFlyt step their own physics)",
         lambda c: not is_host_env(c.env) or c.physics == "auto"),
    Rule("device_envs_run_on_their_engines", "physics",  # check_physics says why first
         "auto or an engine its env runs on (oc-jax envs lists them)",
         lambda c: is_host_env(c.env) or c.physics == "auto" or c.physics in env_engines(c.env)),
)


def check_config(config: Config) -> Config:
    """`config`'s env is one this registry builds or a host env, and its physics one it can ask of
    that env on some device (`ENV_CHECKS`, `check_physics` for a device env, `ENV_RULES`; which
    engine this device runs is `resolve_physics`'s part) -> `config`. A ConfigError names the field
    and the allowed values in one line otherwise."""
    for key, check in ENV_CHECKS.items():
        require(key, getattr(config, key), check)
    if not is_host_env(config.env):
        check_physics(config.env, config.physics)  # the engines it lacks, and why
    check_rules(config, ENV_RULES)
    return config


def make_env(name: str, episode_length: int = 1000, reset_pool: bool = False,
             physics: str = "auto") -> Env:
    """Build env `name` wrapped with TimeLimit(episode_length) -> fresh AutoReset -> EpisodeStats
    (`reset_pool`: the auto-reset draws its fresh states once per rollout, `base.AutoReset`) on the
    engine `resolve_physics(name, physics)` picks."""
    if is_host_env(name):
        raise UnknownEnvError(f"env '{name}' is a host env: it runs through oc_jax.run.host_train "
                              "(oc-jax train dispatches to it), not make_env")
    if name not in _REGISTRY:
        raise UnknownEnvError(f"unknown env '{name}': known envs are {', '.join(known_envs())}")
    engine = resolve_physics(name, physics)
    env = _task(name, engine) if name in TASKS else _REGISTRY[name]()
    return wrap(env, episode_length, reset_pool)


def _gym_mujoco(gym_id: str) -> bool:
    """Whether gymnasium registers `gym_id` as one of its MuJoCo envs (its entry point), without
    building it; False for an unknown id."""
    import gymnasium  # start-up: gymnasium, host envs only

    try:
        entry = gymnasium.spec(gym_id).entry_point
    except Exception:  # noqa: BLE001  (gymnasium raises several kinds for unknown / old ids)
        return False
    return isinstance(entry, str) and entry.startswith("gymnasium.envs.mujoco")


def _gym_model(gym_id: str) -> tuple[Any, float]:
    """(MjModel, seconds per env step) of gymnasium's MuJoCo env `gym_id` (built, read, closed)."""
    import gymnasium  # start-up: gymnasium, host envs only

    env = gymnasium.make(gym_id)
    try:
        u = env.unwrapped
        return u.model, float(u.dt)
    finally:
        env.close()


def render_spec(name: str) -> RenderSpec:
    """What evaluation shows of env `name` (`base.RenderSpec`), without building the env: a v5 task's
    own spec on either engine (also for `gym:<its id>` on the host, the same model), a brax port's,
    the QuadX twin's (also for `pyflyt:<id>`); gymnasium's other MuJoCo envs their model with qpos
    recorded by the host pool; the option timeline for the rest (probes, classic control)."""
    if name in TASKS:
        return tasks.render_spec(TASKS[name])
    if name in BRAX_ENVS:
        return brax_ports.render_spec(name)
    if name == "quadx_waypoints" or (is_host_env(name) and name.startswith("pyflyt:")):
        return quadx.RENDER_SPEC
    if is_host_env(name) and name.startswith("gym:"):
        gym_id = name.split(":", 1)[1]
        if gym_id in TASKS:
            return tasks.render_spec(TASKS[gym_id])
        if _gym_mujoco(gym_id):
            return RenderSpec("mujoco", lambda: _gym_model(gym_id))
    return RenderSpec()
