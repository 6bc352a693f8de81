"""Host-side environments: any gymnasium Box/Box env (and PyFlyt) as a numpy vector env, the env pool.

Envs that cannot live inside a jitted program (PyBullet, gymnasium's MuJoCo envs) are stepped on the
host by `HostVecEnv`: the env pool and its crash guards. oc_jax/envs/host_env.py puts it behind the
`Env` interface, so the compiled `rollout` steps it through a callback with the *same* policy step
and update as every other env. This module is numpy-only (no JAX).

Names (accepted by config validation, see `registry.is_host_env`):

* ``gym:<id>``                   -- ``gymnasium.make(id, max_episode_steps=episode_length)``,
                                    e.g. ``gym:InvertedPendulum-v5``, ``gym:Walker2d-v5``;
* ``pyflyt:<name>``              -- ``gymnasium.make("PyFlyt/<name>")`` (headless: PyBullet DIRECT),
                                    waypoint envs flattened with ``FlattenWaypointEnv(context_length=2)``;
                                    e.g. ``pyflyt:QuadX-Waypoints-v4``. The env keeps its own limits.
                                    Its reset / step / close run inside `oc_jax.quiet.silenced`
                                    (`QuietEnv`): pybullet's per-episode prints stay off the terminal.

`check_env` builds one env and checks its spaces (the pre-flight check before a run folder exists);
unknown ids, missing dependencies and non-Box spaces are one-line `HostEnvError`s.

Semantics of `HostVecEnv.step`, per env (leading axis [N]):

* gymnasium's ``SAME_STEP`` autoreset: a done env is reset inside the step; `obs` is the new episode's
  first observation and `final_obs` the true s_{t+1} (== obs unless done), so no transition crosses an
  episode boundary and a truncation bootstraps from the true final observation.
* actions: the networks act in roughly [-1, 1]; an action is clipped to [-1, 1] and rescaled affinely
  to the Box's [low, high] per dimension (InvertedPendulum: x3; PyFlyt thrust [0, 0.8]). Dimensions
  with an infinite bound are passed through unscaled.
* seeding: episode k of env i is reset with ``episode_seed(base, i, k)`` (`SeededEpisodes`, inside the
  worker), where ``base`` is the seed given to `reset`. With the actions taken since each episode's
  start (recorded here), that makes the vector env's state a small record: `snapshot` /
  `restore` rebuild it exactly by re-seeding and replaying the recorded actions in fresh envs, for
  simulators that cannot be pickled (PyBullet, MuJoCo). `restore` checks that the replay reproduces
  the recorded observation bit for bit and raises `HostEnvError` otherwise (a non-deterministic env).
* a worker that raises is rebuilt in place (`CrashGuard`, any vector mode); an ``async`` worker process
  that dies, or does not answer a step within ``step_timeout`` seconds (a hang), makes the whole vector
  env be rebuilt. The interrupted episode(s) -- the failing env's, or every env's on a rebuild -- are
  reported as *truncated* with reward 0 and ``final_obs`` = the last observation s_t (the step that
  failed was never taken); `crashed[i]` is set and the restart is logged and counted. The next episode
  starts from its own seed as usual, so runs with restarts stay reproducible and resumable.
* episode statistics (return, length, and numeric values of the last step's info, e.g. PyFlyt's
  ``num_targets_reached`` / ``env_complete``) are tracked here, valid where `done`.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import signal
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import gymnasium
import gymnasium.vector as gv
import numpy as np
from gymnasium.spaces import Box

from oc_jax.quiet import silenced

log = logging.getLogger("oc_jax.host")

EXTRA_HINT = {"pyflyt": "pip install -e .[pyflyt] && pip install --no-deps pyflyt==0.29.0",
              "mujoco": "pip install 'gymnasium[mujoco]'"}
# Info keys reported per finished episode (when the env provides them).
EPISODE_INFO_KEYS = ("num_targets_reached", "env_complete", "collision", "out_of_bounds")


class HostEnvError(ValueError):
    """A host env cannot be built (unsupported spaces, missing optional dependency, bad name)."""


def _gym_error_line(e: Exception) -> str:
    return (str(e).strip().splitlines() or [type(e).__name__])[0][:200]


def pyflyt_ids() -> tuple[str, ...]:
    """Registered PyFlyt env names (without the `PyFlyt/` prefix); imports PyFlyt quietly."""
    _import_pyflyt("pyflyt:")
    return tuple(sorted(k.split("/", 1)[1] for k in gymnasium.registry if k.startswith("PyFlyt/")))


def _import_pyflyt(name: str) -> None:
    try:
        with silenced():  # pybullet prints its build time on import
            import PyFlyt.gym_envs  # noqa: F401  # optional: PyFlyt (registers the PyFlyt ids)
    except ImportError as e:
        raise HostEnvError(f"env '{name}' needs the optional dependency PyFlyt ({e}): "
                           f"{EXTRA_HINT['pyflyt']}") from None


class QuietEnv(gymnasium.Wrapper):
    """Runs reset / step / close of a chatty env (PyFlyt, pybullet) inside `oc_jax.quiet.silenced`:
    its known noise is dropped, any other output passed on to stderr."""

    def reset(self, **kw):
        with silenced():
            return self.env.reset(**kw)

    def step(self, action):
        with silenced():
            return self.env.step(action)

    def close(self):
        with silenced():
            return self.env.close()


def env_factory(name: str, episode_length: int = 1000) -> Callable[[], Any]:
    """A thunk building one gymnasium env for a host env name (HostEnvError, one line, for an id
    gymnasium / PyFlyt does not know or a missing dependency)."""
    gym = gymnasium
    if name.startswith("gym:"):
        env_id = name[len("gym:"):]

        def make() -> Any:
            try:
                return gym.make(env_id, max_episode_steps=episode_length)
            except gym.error.DependencyNotInstalled as e:
                raise HostEnvError(f"env '{name}': missing dependency ({_gym_error_line(e)}); "
                                   f"{EXTRA_HINT['mujoco']}") from None
            except ImportError as e:  # the v2/v3 MuJoCo ids (mujoco-py, gone from gymnasium), ...
                raise HostEnvError(f"env '{name}': gymnasium cannot make '{env_id}' "
                                   f"({_gym_error_line(e)}); the MuJoCo tasks are gym:<Task>-v5 "
                                   "(e.g. gym:Hopper-v5) or the device envs (oc-jax envs)") from None
            except (gym.error.Error, ValueError, TypeError) as e:  # NameNotFound, VersionNotFound, ...
                raise HostEnvError(f"env '{name}': gymnasium cannot make '{env_id}' "
                                   f"({_gym_error_line(e)}); use gym:<a registered gymnasium id with "
                                   "Box spaces>, e.g. gym:Pendulum-v1") from None

        return make
    if name.startswith("pyflyt:"):
        env_id = name[len("pyflyt:"):]

        def make_pyflyt() -> Any:
            _import_pyflyt(name)
            from PyFlyt.gym_envs import FlattenWaypointEnv  # optional: PyFlyt, pyflyt: envs only

            if f"PyFlyt/{env_id}" not in gym.registry:
                raise HostEnvError(f"env '{name}': unknown PyFlyt id; known: "
                                   f"{', '.join('pyflyt:' + k for k in pyflyt_ids())}")
            try:
                with silenced():
                    env = gym.make(f"PyFlyt/{env_id}", render_mode=None)  # None: DIRECT, headless
            except (gym.error.Error, ValueError, TypeError) as e:
                raise HostEnvError(f"env '{name}': PyFlyt cannot make it ({_gym_error_line(e)})") \
                    from None
            if "Waypoints" in env_id:
                env = FlattenWaypointEnv(env, context_length=2)
            return QuietEnv(env)

        return make_pyflyt
    raise HostEnvError(f"unknown host env '{name}': use gym:<gymnasium id> or pyflyt:<PyFlyt id>")


def check_env(name: str, episode_length: int = 1000) -> int:
    """Build one env of host env `name`, check its spaces, close it -> its action size.

    The pre-flight check of `oc-jax train` / `sweep`: an unknown id, a missing dependency or a
    non-Box space is a one-line `HostEnvError` before any run folder exists."""
    env = env_factory(name, episode_length)()
    try:
        _, low, _ = check_spaces(env, name)
    finally:
        with silenced():
            env.close()
    return int(low.shape[0])


def check_spaces(env: Any, name: str) -> tuple[int, np.ndarray, np.ndarray]:
    """Box observation and Box action spaces only -> (obs_dim, action_low, action_high)."""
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


def episode_seed(base: int, index: int, episode: int) -> int:
    """Reset seed of episode `episode` of env `index` in a vector env seeded with `base`."""
    return int(np.random.SeedSequence([int(base), int(index), int(episode)]).generate_state(1)[0])


class SeededEpisodes(gymnasium.Wrapper):
    """Env `index` of a vector env: every episode starts from its own seed, and a recorded episode
    can be replayed.

    ``reset(seed=s)`` starts the stream ``base = s`` at episode 0; ``reset()`` (gymnasium's autoreset)
    starts the next episode; episode k is reset with ``episode_seed(base, index, k)``. `replay` (called
    through the vector env after ``set_attr("replay_args", (base, k, actions))``) resets episode k and
    steps the given actions, leaving the env exactly where it was when they were recorded.
    """

    def __init__(self, make: Callable[[], Any], index: int):
        if multiprocessing.parent_process() is not None:  # an async worker: Ctrl-C is the trainer's

            signal.signal(signal.SIGINT, signal.SIG_IGN)
        super().__init__(make())
        self.index, self.base, self.episode = index, 0, -1
        self.start_targets = np.zeros((0, 3), np.float32)
        self.replay_args: tuple[int, int, np.ndarray] | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.base, self.episode = int(seed), 0
        else:
            self.episode += 1
        out = self.env.reset(seed=episode_seed(self.base, self.index, self.episode), options=options)
        self._record_targets()
        return out

    def _record_targets(self) -> None:
        targets = getattr(getattr(self.env.unwrapped, "waypoints", None), "targets", None)
        if targets is not None:  # PyFlyt drops reached waypoints: keep the episode's start set
            self.start_targets = np.array(targets, np.float32).reshape(-1, 3)

    def replay(self) -> tuple[Any, tuple[str, ...], int]:
        """-> (observation after the replayed actions, reset-info keys, steps replayed before an
        episode end: == len(actions) unless the replay diverged)."""
        base, episode, actions = self.replay_args
        self.replay_args = None
        self.base, self.episode = int(base), int(episode)
        obs, info = self.env.reset(seed=episode_seed(self.base, self.index, self.episode))
        self._record_targets()
        keys = tuple(info)
        for t, a in enumerate(actions):
            obs, _, terminated, truncated, _ = self.env.step(a)
            if terminated or truncated:  # recorded actions never end an episode: diverged
                return obs, keys, t
        return obs, keys, len(actions)

    def probe(self) -> dict[str, np.ndarray]:
        """What evaluation records of the current state besides the observation: for PyFlyt the
        drone position [3] and the waypoints of the running episode as it started [K, 3]; for
        gymnasium's MuJoCo envs qpos [nq] and qvel [nv]; {} for other envs."""
        u = self.env.unwrapped
        data = getattr(u, "data", None)
        if hasattr(data, "qpos") and hasattr(data, "qvel") and hasattr(u, "model"):
            return {"qpos": np.array(data.qpos, np.float32), "qvel": np.array(data.qvel, np.float32)}
        if not (hasattr(u, "waypoints") and hasattr(getattr(u, "env", None), "state")):
            return {}
        return {"position": np.array(u.env.state(0)[-1], np.float32),
                "targets": self.start_targets}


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
    """N gymnasium envs behind one numpy step; `vector` is "sync" (default) or "async".

    `step_timeout` (seconds, async only; None: wait forever) bounds how long a step may take before
    the worker is considered hung and the vector env rebuilt.
    """

    def __init__(self, name: str, num_envs: int, episode_length: int = 1000,
                 vector: str = "sync", make: Callable[[], Any] | None = None,
                 episode_info_keys: tuple[str, ...] = EPISODE_INFO_KEYS,
                 step_timeout: float | None = None):
        if vector not in ("sync", "async"):
            raise HostEnvError(f"vector must be 'sync' or 'async' (got {vector!r})")
        self.name, self.num_envs, self.vector = name, num_envs, vector
        self.step_timeout = step_timeout if step_timeout else None
        self._make_one = make if make is not None else env_factory(name, episode_length)
        probe = self._make_one()
        try:
            self.observation_size, self.action_low, self.action_high = check_spaces(probe, name)
            self.action_dtype = np.dtype(probe.action_space.dtype)
            _, info = probe.reset(seed=0)
        finally:
            probe.close()
        self.action_size = self.action_low.shape[0]
        self._finite = np.isfinite(self.action_low) & np.isfinite(self.action_high)
        # episode metrics: the wanted keys this env reports at reset (fixed from here on)
        self.episode_info_keys = tuple(k for k in episode_info_keys if k in info)
        self.restarts = 0  # whole-vector rebuilds + per-env CrashGuard rebuilds
        self._vec = self._build()
        self._obs = np.zeros((num_envs, self.observation_size), np.float32)
        self._ret = np.zeros(num_envs, np.float64)
        self._len = np.zeros(num_envs, np.int32)
        # the replay record: seed stream, episode index per env, actions since each episode's start
        self._base = 0
        self._episode = np.zeros(num_envs, np.int64)
        self._actions: list[list[np.ndarray]] = [[] for _ in range(num_envs)]

    # -- construction ------------------------------------------------------------------------
    def _build(self):
        fns = [partial(SeededEpisodes, partial(CrashGuard, self._make_one), i)
               for i in range(self.num_envs)]
        if self.vector == "sync":
            return gv.SyncVectorEnv(fns, autoreset_mode=gv.AutoresetMode.SAME_STEP)
        # spawn: no fork of a process running XLA threads; CrashGuard runs inside each worker.
        # No shared memory: observations come back through the workers' pipes, so a process stopped
        # at once (os._exit after a signal, kill -9) leaves no shared-memory block behind; `close`
        # releases the error queue's semaphores (`_release`)
        return gv.AsyncVectorEnv(fns, autoreset_mode=gv.AutoresetMode.SAME_STEP, context="spawn",
                                 shared_memory=False)

    def _start(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """Put env i at episode self._episode[i] after self._actions[i] (reset + replay, in the
        workers) -> (obs [N, D], reset-info keys of env 0)."""
        self._vec.set_attr("replay_args", [
            (self._base, int(k), np.asarray(a, self.action_dtype).reshape(len(a), self.action_size))
            for k, a in zip(self._episode, self._actions)])
        out = self._vec.call("replay")
        for i, (_, _, n) in enumerate(out):
            if n != len(self._actions[i]):
                raise HostEnvError(
                    f"env {i} of '{self.name}': replaying its episode {self._episode[i]} ended it after "
                    f"{n + 1} of {len(self._actions[i])} recorded actions: the env is not deterministic "
                    "given its reset seed and actions, so its state cannot be restored")
        return np.stack([self._flat1(o) for o, _, _ in out]), tuple(out[0][1])

    def _flat1(self, obs: Any) -> np.ndarray:
        return np.asarray(obs, np.float32).reshape(self.observation_size)

    # -- interface ---------------------------------------------------------------------------
    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """[-1, 1] (clipped) -> [low, high] per dimension; infinite-bound dims pass through."""
        a = np.asarray(action, np.float64)
        c = np.clip(a, -1.0, 1.0)
        scaled = self.action_low + (c + 1.0) * 0.5 * (self.action_high - self.action_low)
        return np.where(self._finite, scaled, a).astype(self.action_dtype)

    def reset(self, seed: int) -> np.ndarray:
        """Start every env's seed stream at `seed` (episode k of env i: episode_seed(seed, i, k));
        -> obs float32 [N, D]."""
        self._base = int(seed)
        self._episode[:] = 0
        self._actions = [[] for _ in range(self.num_envs)]
        self._obs, _ = self._start()
        self._ret[:] = 0.0
        self._len[:] = 0
        return self._obs

    def _flat(self, obs: Any) -> np.ndarray:
        return np.asarray(obs, np.float32).reshape(self.num_envs, self.observation_size)

    def _vec_step(self, action: np.ndarray):
        if self.vector == "async":
            self._vec.step_async(action)
            return self._vec.step_wait(timeout=self.step_timeout)
        return self._vec.step(action)

    def _rebuild(self, error: BaseException) -> HostStep:
        """A dead or hung worker: rebuild every env, each episode counted as truncated."""
        n = self.num_envs
        self.restarts += 1
        kind = "timed out" if isinstance(error, multiprocessing.TimeoutError) else "failed"
        log.warning("host vector env %s (%s: %s); rebuilding all %d envs (episodes counted as "
                    "truncated)", kind, type(error).__name__, error, n)
        _shutdown(self._vec)
        self._vec = self._build()
        final = self._obs.copy()
        self._episode += 1
        self._actions = [[] for _ in range(n)]
        self._obs, _ = self._start()
        ret, length = self._ret.astype(np.float32), self._len + 1
        self._ret[:] = 0.0
        self._len[:] = 0
        nan = {k: np.full(n, np.nan, np.float32) for k in self.episode_info_keys}
        ones = np.ones(n, bool)
        return HostStep(self._obs, np.zeros(n, np.float32), ~ones, ones, final, ret, length, ones, nan)

    def step(self, action: np.ndarray) -> HostStep:
        """Step all envs with a network action [N, A] (scaled here); see the module docstring."""
        n = self.num_envs
        scaled = self.scale_action(action)
        try:
            obs, reward, term, trunc, info = self._vec_step(scaled)
        except Exception as e:  # noqa: BLE001 - a dead / hung async worker, or a failing sync env
            return self._rebuild(e)
        obs = self._flat(obs)
        reward = np.asarray(reward, np.float64)
        term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
        trunc = trunc & ~term
        done = term | trunc
        final = obs.copy()
        crashed = np.zeros(n, bool)
        ep_info = {k: np.full(n, np.nan, np.float32) for k in self.episode_info_keys}
        for i in range(n):
            if done[i]:
                self._episode[i] += 1
                self._actions[i] = []
            else:
                self._actions[i].append(scaled[i].copy())
        if done.any():
            f_obs, f_mask = info.get("final_obs"), info.get("_final_obs")
            f_info = info.get("final_info", {})
            for i in np.flatnonzero(done):
                if f_mask is not None and f_mask[i]:
                    final[i] = self._flat1(f_obs[i])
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

    def probe(self) -> dict[str, np.ndarray]:
        """`SeededEpisodes.probe` of every env, stacked: {key: [N, ...]} ({}: nothing to probe)."""
        out = self._vec.call("probe")
        return {k: np.stack([o[k] for o in out]) for k in out[0]} if out and out[0] else {}

    # -- checkpointing ---------------------------------------------------------------------------
    def snapshot(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The vector env's state as (arrays, JSON-able meta): enough for `restore` to rebuild it."""
        lens = np.array([len(a) for a in self._actions], np.int32)
        acts = np.zeros((self.num_envs, int(lens.max(initial=0)), self.action_size), self.action_dtype)
        for i, a in enumerate(self._actions):
            if a:
                acts[i, :len(a)] = np.stack(a)
        arrays = {"episode": self._episode.copy(), "action_len": lens, "actions": acts,
                  "obs": self._obs.copy(), "ret": self._ret.copy(), "len": self._len.copy()}
        meta = {"base_seed": self._base, "restarts": self.restarts,
                "episode_info_keys": list(self.episode_info_keys), "max_actions": int(acts.shape[1])}
        return arrays, meta

    def snapshot_shapes(self, meta: dict[str, Any]) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """(shape, dtype) of each `snapshot` array, for a snapshot with this meta."""
        n, d = self.num_envs, self.observation_size
        return {"episode": ((n,), np.dtype(np.int64)), "action_len": ((n,), np.dtype(np.int32)),
                "actions": ((n, int(meta["max_actions"]), self.action_size), self.action_dtype),
                "obs": ((n, d), np.dtype(np.float32)), "ret": ((n,), np.dtype(np.float64)),
                "len": ((n,), np.dtype(np.int32))}

    def restore(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> np.ndarray:
        """Rebuild the state `snapshot` described (fresh envs: re-seed, replay) -> obs [N, D].
        Raises HostEnvError unless the replay reproduces the recorded observations exactly."""
        self._base, self.restarts = int(meta["base_seed"]), int(meta["restarts"])
        self.episode_info_keys = tuple(meta["episode_info_keys"])
        self._episode = np.asarray(arrays["episode"], np.int64).copy()
        lens = np.asarray(arrays["action_len"])
        acts = np.asarray(arrays["actions"])
        self._actions = [[acts[i, t].copy() for t in range(lens[i])] for i in range(self.num_envs)]
        obs, _ = self._start()
        want = np.asarray(arrays["obs"], np.float32)
        for i in range(self.num_envs):
            if not np.array_equal(obs[i], want[i]):
                raise HostEnvError(
                    f"env {i} of '{self.name}': replaying {lens[i]} recorded actions from its episode "
                    f"seed gave a different observation than the checkpoint (max |diff| "
                    f"{float(np.max(np.abs(obs[i] - want[i]))):.3g}): the env is not deterministic "
                    "given its reset seed and actions, so the run cannot be resumed exactly")
        self._obs = obs
        self._ret = np.asarray(arrays["ret"], np.float64).copy()
        self._len = np.asarray(arrays["len"], np.int32).copy()
        return self._obs

    def close(self) -> None:
        _shutdown(self._vec)
        _release(self._vec)


def _shutdown(vec: Any) -> None:
    """Close a vector env that may be broken (dead or hung async workers): never raises."""
    try:
        vec.close(terminate=True) if hasattr(vec, "processes") else vec.close()
        return
    except Exception:  # noqa: BLE001
        pass
    for p in getattr(vec, "processes", []):
        if p.is_alive():
            p.kill()
        p.join(timeout=5)
    vec.closed = True


def _release(vec: Any) -> None:
    """Drop a closed async vector env's error queue and worker handles and collect them now, so the
    queue's semaphores are unregistered even if the process then leaves at once (`os._exit` after
    a signal during a compile): else multiprocessing's resource tracker warns of leaked ones."""
    if hasattr(vec, "processes"):
        vec.error_queue, vec.processes = None, []
        gc.collect()


def _masked(info: dict, key: str, i: int, default: Any) -> Any:
    """info[key][i] of a gymnasium vector info dict (with its "_key" mask), else default."""
    if key not in info:
        return default
    mask = info.get("_" + key)
    if mask is not None and not mask[i]:
        return default
    return info[key][i]
