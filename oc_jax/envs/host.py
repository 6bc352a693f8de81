"""Host-side environments: any gymnasium Box/Box env (and PyFlyt) as a numpy vector env.

Envs that cannot live inside a jitted program (PyBullet, gymnasium's MuJoCo envs) are stepped on the
host by `HostVecEnv`; `oc_jax.host_train` drives it with the *same* jitted policy step and update
as the on-device path. This module is numpy-only (no JAX).

Names (accepted by config validation, see `registry.is_host_env`):

* ``gym:<id>``                   -- ``gymnasium.make(id, max_episode_steps=episode_length)``,
                                    e.g. ``gym:InvertedPendulum-v5``, ``gym:Walker2d-v5``;
* ``pyflyt:<name>``              -- ``gymnasium.make("PyFlyt/<name>")`` (headless: PyBullet DIRECT),
                                    waypoint envs flattened with ``FlattenWaypointEnv(context_length=2)``;
                                    e.g. ``pyflyt:QuadX-Waypoints-v4``. The env keeps its own limits.

Semantics of `HostVecEnv.step`, per env (leading axis [N]):

* gymnasium's ``SAME_STEP`` autoreset: a done env is reset inside the step; `obs` is the new episode's
  first observation and `final_obs` the true s_{t+1} (== obs unless done), so no transition crosses an
  episode boundary and a truncation bootstraps from the true final observation.
* actions: the networks act in roughly [-1, 1]; an action is clipped to [-1, 1] and rescaled affinely
  to the Box's [low, high] per dimension (InvertedPendulum: x3; PyFlyt thrust [0, 0.8]). Dimensions
  with an infinite bound are passed through unscaled.
* a worker that raises (or, with ``vector="async"``, dies) is rebuilt: with the ``sync`` vector env
  only the failing env is rebuilt (`CrashGuard`), otherwise the whole vector env. The interrupted
  episode is reported as *truncated* with reward 0 and ``final_obs`` = the last observation s_t (the
  step that crashed was never taken), `crashed[i]` is set and the restart is logged and counted.
* episode statistics (return, length, and numeric values of the last step's info, e.g. PyFlyt's
  ``num_targets_reached`` / ``env_complete``) are tracked here, valid where `done`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import gymnasium
import numpy as np

log = logging.getLogger("oc_jax.host")

EXTRA_HINT = {"pyflyt": "pip install -e .[pyflyt] && pip install --no-deps pyflyt==0.29.0",
              "mujoco": "pip install 'gymnasium[mujoco]'"}
# Info keys reported per finished episode (when the env provides them).
EPISODE_INFO_KEYS = ("num_targets_reached", "env_complete", "collision", "out_of_bounds")


class HostEnvError(ValueError):
    """A host env cannot be built (unsupported spaces, missing optional dependency, bad name)."""


def env_factory(name: str, episode_length: int = 1000) -> Callable[[], Any]:
    """A thunk building one gymnasium env for a host env name."""
    gym = gymnasium
    if name.startswith("gym:"):
        env_id = name[len("gym:"):]

        def make() -> Any:
            try:
                return gym.make(env_id, max_episode_steps=episode_length)
            except gym.error.DependencyNotInstalled as e:
                raise HostEnvError(f"env '{name}': missing dependency ({e}); "
                                   f"{EXTRA_HINT['mujoco']}") from None

        return make
    if name.startswith("pyflyt:"):
        env_id = name[len("pyflyt:"):]

        def make_pyflyt() -> Any:
            try:
                import PyFlyt.gym_envs  # noqa: F401  (registers the PyFlyt/ ids)
                from PyFlyt.gym_envs import FlattenWaypointEnv
            except ImportError as e:
                raise HostEnvError(f"env '{name}' needs the optional dependency PyFlyt ({e}): "
                                   f"{EXTRA_HINT['pyflyt']}") from None
            env = gym.make(f"PyFlyt/{env_id}", render_mode=None)  # None: pybullet DIRECT, headless
            if "Waypoints" in env_id:
                env = FlattenWaypointEnv(env, context_length=2)
            return env

        return make_pyflyt
    raise HostEnvError(f"unknown host env '{name}': use gym:<gymnasium id> or pyflyt:<PyFlyt id>")


def check_spaces(env: Any, name: str) -> tuple[int, np.ndarray, np.ndarray]:
    """Box observation and Box action spaces only -> (obs_dim, action_low, action_high)."""
    from gymnasium.spaces import Box

    obs_sp, act_sp = env.observation_space, env.action_space
    if not (isinstance(obs_sp, Box) and isinstance(act_sp, Box)):
        raise HostEnvError(f"env '{name}': only Box observation and Box action spaces are supported "
                           f"(got observation {type(obs_sp).__name__}, action "
                           f"{type(act_sp).__name__}); flatten or wrap the env first")
    return (int(np.prod(obs_sp.shape)), np.asarray(act_sp.low, np.float64).reshape(-1),
            np.asarray(act_sp.high, np.float64).reshape(-1))


class CrashGuard(gymnasium.Wrapper):
    """An exception in `step` rebuilds the wrapped env and reports the episode as truncated
    (reward 0, obs = the last observation, info["worker_crashed"] = True)."""

    def __init__(self, make: Callable[[], Any]):
        super().__init__(make())
        self._make = make
        self._last_obs: Any = None
        self.restarts = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        return obs, dict(info)  # a copy: PyFlyt reuses one info dict across reset/step

    def step(self, action):
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        except Exception as e:  # noqa: BLE001 - any worker failure is survivable
            self.restarts += 1
            log.warning("host env worker raised %s: %s; rebuilding it (episode counted as "
                        "truncated)", type(e).__name__, e)
            try:
                self.env.close()
            except Exception:  # noqa: BLE001
                pass
            self.env = self._make()
            return self._last_obs, 0.0, False, True, {"worker_crashed": True}
        self._last_obs = obs
        return obs, reward, terminated, truncated, dict(info)


class HostStep(NamedTuple):
    """numpy arrays [N, ...] describing one vector step (see module docstring)."""

    obs: np.ndarray  # float32 [N, D] observation to act on next (reset obs where done)
    reward: np.ndarray  # float32 [N]
    terminated: np.ndarray  # bool [N]
    truncated: np.ndarray  # bool [N]
    final_obs: np.ndarray  # float32 [N, D] true s_{t+1}
    episode_return: np.ndarray  # float32 [N] including this step (finished totals where done)
    episode_length: np.ndarray  # int32 [N]
    crashed: np.ndarray  # bool [N]
    episode_info: dict[str, np.ndarray]  # float32 [N] per EPISODE_INFO_KEYS found (NaN if absent)


class HostVecEnv:
    """N gymnasium envs behind one numpy step; `vector` is "sync" (default) or "async"."""

    def __init__(self, name: str, num_envs: int, episode_length: int = 1000,
                 vector: str = "sync", make: Callable[[], Any] | None = None,
                 episode_info_keys: tuple[str, ...] = EPISODE_INFO_KEYS):
        if vector not in ("sync", "async"):
            raise HostEnvError(f"vector must be 'sync' or 'async' (got {vector!r})")
        self.name, self.num_envs, self.vector = name, num_envs, vector
        self._make_one = make if make is not None else env_factory(name, episode_length)
        probe = self._make_one()
        try:
            self.observation_size, self.action_low, self.action_high = check_spaces(probe, name)
        finally:
            probe.close()
        self.action_size = self.action_low.shape[0]
        self._finite = np.isfinite(self.action_low) & np.isfinite(self.action_high)
        self._wanted_info_keys = episode_info_keys
        self.episode_info_keys: tuple[str, ...] = ()  # set by `reset`
        self.restarts = 0  # whole-vector rebuilds + per-env CrashGuard rebuilds
        self._vec = self._build()
        self._obs = np.zeros((num_envs, self.observation_size), np.float32)
        self._ret = np.zeros(num_envs, np.float64)
        self._len = np.zeros(num_envs, np.int32)
        self._seed: int | None = None

    # -- construction ------------------------------------------------------------------------
    def _build(self):
        import gymnasium.vector as gv

        make_one = self._make_one
        if self.vector == "sync":
            fns = [lambda: CrashGuard(make_one) for _ in range(self.num_envs)]
            return gv.SyncVectorEnv(fns, autoreset_mode=gv.AutoresetMode.SAME_STEP)
        # spawn: no fork of a process running XLA threads; CrashGuard runs inside each worker
        return gv.AsyncVectorEnv([partial(CrashGuard, make_one) for _ in range(self.num_envs)],
                                 autoreset_mode=gv.AutoresetMode.SAME_STEP, context="spawn")

    # -- interface ---------------------------------------------------------------------------
    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """[-1, 1] (clipped) -> [low, high] per dimension; infinite-bound dims pass through."""
        a = np.asarray(action, np.float64)
        c = np.clip(a, -1.0, 1.0)
        scaled = self.action_low + (c + 1.0) * 0.5 * (self.action_high - self.action_low)
        return np.where(self._finite, scaled, a).astype(self._vec.single_action_space.dtype)

    def reset(self, seed: int) -> np.ndarray:
        """Reset all envs (env i gets seed + i); -> obs float32 [N, D]."""
        self._seed = seed
        obs, info = self._vec.reset(seed=seed)
        # episode metrics: the wanted keys this env actually reports (fixed from here on)
        self.episode_info_keys = tuple(k for k in self._wanted_info_keys if k in info)
        self._obs = self._flat(obs)
        self._ret[:] = 0.0
        self._len[:] = 0
        return self._obs

    def _flat(self, obs: Any) -> np.ndarray:
        return np.asarray(obs, np.float32).reshape(self.num_envs, self.observation_size)

    def step(self, action: np.ndarray) -> HostStep:
        """Step all envs with a network action [N, A] (scaled here); see the module docstring."""
        n = self.num_envs
        try:
            obs, reward, term, trunc, info = self._vec.step(self.scale_action(action))
        except Exception as e:  # noqa: BLE001 - a dead async worker, or a failing sync env
            self.restarts += 1
            log.warning("host vector env failed (%s: %s); rebuilding all %d envs (episodes counted "
                        "as truncated)", type(e).__name__, e, n)
            try:
                self._vec.close()
            except Exception:  # noqa: BLE001
                pass
            self._vec = self._build()
            final = self._obs.copy()
            seed = None if self._seed is None else self._seed + 7919 * self.restarts
            new_obs, _ = self._vec.reset(seed=seed)
            self._obs = self._flat(new_obs)
            ret, length = self._ret.astype(np.float32), self._len + 1
            self._ret[:] = 0.0
            self._len[:] = 0
            nan = {k: np.full(n, np.nan, np.float32) for k in self.episode_info_keys}
            ones = np.ones(n, bool)
            return HostStep(self._obs, np.zeros(n, np.float32), ~ones, ones, final, ret, length,
                            ones, nan)
        obs = self._flat(obs)
        reward = np.asarray(reward, np.float64)
        term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
        trunc = trunc & ~term
        done = term | trunc
        final = obs.copy()
        crashed = np.zeros(n, bool)
        ep_info = {k: np.full(n, np.nan, np.float32) for k in self.episode_info_keys}
        if done.any():
            f_obs, f_mask = info.get("final_obs"), info.get("_final_obs")
            f_info = info.get("final_info", {})
            for i in np.flatnonzero(done):
                if f_mask is not None and f_mask[i]:
                    final[i] = np.asarray(f_obs[i], np.float32).reshape(-1)
                crashed[i] = _masked(f_info, "worker_crashed", i, False)
                for k in self.episode_info_keys:
                    v = _masked(f_info, k, i, None)
                    if v is not None:
                        ep_info[k][i] = float(v)
        self.restarts += int(crashed.sum())
        self._ret += reward
        self._len += 1
        ret, length = self._ret.astype(np.float32), self._len.copy()
        self._ret[done] = 0.0
        self._len[done] = 0
        self._obs = obs
        return HostStep(obs, reward.astype(np.float32), term, trunc, final, ret, length, crashed,
                        ep_info)

    def close(self) -> None:
        self._vec.close()


def _masked(info: dict, key: str, i: int, default: Any) -> Any:
    """info[key][i] of a gymnasium vector info dict (with its "_key" mask), else default."""
    if key not in info:
        return default
    mask = info.get("_" + key)
    if mask is not None and not mask[i]:
        return default
    return info[key][i]
