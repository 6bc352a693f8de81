"""The host env pool as an `Env`: gymnasium and PyFlyt envs stepped from inside the compiled rollout.

`HostEnv(pool)` puts a `HostVecEnv` (oc_jax/envs/host_pool.py: numpy envs on the host, with their crash
guards, timeouts and replay record) behind the batched `Env` interface of oc_jax/envs/base.py, so
training (`oc_jax.core.train.make_train(config, env=HostEnv(pool))`) and evaluation run the one
`oc_jax.core.rollout.rollout` for host envs too: the same act / arrive / option bookkeeping, the
same key splits, the same update, in one compiled program per update.

* `reset_batch(rng, n)` -- one ordered `jax.experimental.io_callback` to `pool.reset(seed)` with
  seed = randint(rng, 0, 2**31 - 1): every env's episode seeds derive from it (`episode_seed`);
* `step_batch(state, action)` -- one ordered io_callback to `pool.step(action)` per env step.

Ordered callbacks run exactly once each, in program order (XLA never drops, repeats or reorders
them), which is what a stateful pool needs; they cannot be vmapped, so a host program runs one
seed (config `num_seeds: 1`; seeds are separate runs). The env "state" in the program is only the
pool's outputs of the last step ([N, ...] leaves): the pool itself holds the simulators.

What a step returns, per env [N]: obs (the reset obs where done), final_obs (the true s_{t+1}),
reward, terminated, truncated, and in `info` the pool's episode_return / episode_length, `crashed`
(a worker failure ended the episode, see host_pool.py), `restarts` (worker rebuilds so far) and
``episode_<key>`` for each PyFlyt-style episode-info key the env reports (NaN where not done).
`episode_metrics` turns them into the per-update metrics host runs log. With `probe=True`
(evaluation) `state.inner` also holds `pool.probe()` of the state the env continues from.

A callback that raises is remembered in `error` (the program fails with XLA's wrapper of it; the
driver re-raises the original). `env_seconds` (time inside pool steps) and `last_step_end` (the
clock when the last step returned) let the driver split a program's time into acting and update.
The pool can be swapped (`attach`) for another one of the same sizes, so a compiled program is
reused across runs of one static config in a process.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

from oc_jax.envs.base import Env, EnvState
from oc_jax.envs.host_pool import HostVecEnv

STEP_KEYS = ("episode_return", "episode_length", "crashed", "restarts")


class HostEnv(Env):
    """A `HostVecEnv` of N envs as one batched `Env` (see the module docstring)."""

    def __init__(self, pool: HostVecEnv, probe: bool = False):
        self.pool = pool
        self.num_envs, self._obs_size, self._act_size = (pool.num_envs, pool.observation_size,
                                                         pool.action_size)
        self.info_keys = tuple(pool.episode_info_keys)
        self.log_info_keys = ("crashed", "restarts", *(f"episode_{k}" for k in self.info_keys))
        self.probe = probe
        self._probe_shapes = ({k: jax.ShapeDtypeStruct(v.shape, v.dtype)
                               for k, v in self._probe_now(reset=True).items()} if probe else {})
        self.error: BaseException | None = None
        self.env_seconds, self.last_step_end = 0.0, 0.0

    def attach(self, pool: HostVecEnv) -> HostEnv:
        """Step `pool` from now on (same sizes and info keys as the one this was built for)."""
        if (pool.num_envs, pool.observation_size, pool.action_size,
                tuple(pool.episode_info_keys)) != (self.num_envs, self._obs_size, self._act_size,
                                                   self.info_keys):
            raise ValueError("HostEnv.attach: the pool differs in sizes or episode-info keys")
        self.pool, self.error = pool, None
        return self

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._act_size

    def reset(self, rng: jax.Array) -> EnvState:
        raise TypeError("HostEnv is a batch of envs: use reset_batch")

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        raise TypeError("HostEnv is a batch of envs: use step_batch")

    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        raise TypeError("HostEnv is a batch of envs: use physics_batch")

    def physics_batch(self, state: EnvState) -> dict[str, jax.Array]:
        """The pool's probe of the states the envs continue from ({} unless `probe=True`)."""
        return dict(state.inner)

    # -- the callbacks' host side (numpy) ------------------------------------------------------
    def _probe_now(self, reset: bool = False) -> dict[str, np.ndarray]:
        if reset:  # the probe's shapes need a reset pool (PyFlyt builds its simulator there)
            self.pool.reset(0)
        return self.pool.probe()

    def _guarded(self, fn, *args):
        try:
            return fn(*args)
        except BaseException as e:  # noqa: BLE001  (re-raised by the driver, see `error`)
            self.error = e
            raise

    def _reset_host(self, seed: np.ndarray):
        obs = self.pool.reset(int(seed))
        return np.asarray(obs, np.float32), self._probe_out()

    def _probe_out(self) -> dict[str, np.ndarray]:
        if not self.probe:
            return {}
        p = self.pool.probe()
        return {k: np.asarray(p[k], s.dtype).reshape(s.shape) for k, s in self._probe_shapes.items()}

    def _step_host(self, action: np.ndarray):
        t0 = time.perf_counter()
        s = self.pool.step(np.asarray(action, np.float32))
        n = self.num_envs
        out = (np.asarray(s.obs, np.float32), np.asarray(s.final_obs, np.float32),
               np.asarray(s.reward, np.float32), np.asarray(s.terminated, bool),
               np.asarray(s.truncated, bool),
               {"episode_return": np.asarray(s.episode_return, np.float32),
                "episode_length": np.asarray(s.episode_length, np.int32),
                "crashed": np.asarray(s.crashed, bool),
                "restarts": np.full(n, self.pool.restarts, np.int32),
                **{f"episode_{k}": np.asarray(s.episode_info.get(k, np.full(n, np.nan)), np.float32)
                   for k in self.info_keys}},
               self._probe_out())
        self.last_step_end = time.perf_counter()
        self.env_seconds += self.last_step_end - t0
        return out

    # -- the batched Env interface (traced) ------------------------------------------------------
    def _shapes(self):
        n, d = self.num_envs, self._obs_size
        sd = jax.ShapeDtypeStruct
        f32 = jnp.float32
        obs = sd((n, d), f32)
        info = {"episode_return": sd((n,), f32), "episode_length": sd((n,), jnp.int32),
                "crashed": sd((n,), jnp.bool_), "restarts": sd((n,), jnp.int32),
                **{f"episode_{k}": sd((n,), f32) for k in self.info_keys}}
        return obs, info, dict(self._probe_shapes)

    def reset_batch(self, rng: jax.Array, n: int) -> EnvState:
        if n != self.num_envs:
            raise ValueError(f"HostEnv has {self.num_envs} envs (asked for {n})")
        seed = jax.random.randint(rng, (), 0, 2**31 - 1)
        obs_s, info_s, probe_s = self._shapes()
        obs, probe = io_callback(lambda s: self._guarded(self._reset_host, s), (obs_s, probe_s),
                                 seed, ordered=True)
        return self.initial_state(obs, probe)

    def initial_state(self, obs: jax.Array, probe: dict | None = None) -> EnvState:
        """The state after a reset (or a restore) with observations obs [N, D]."""
        _, info_s, probe_s = self._shapes()
        info = {k: (jnp.full(s.shape, jnp.nan, s.dtype) if k.startswith("episode_") and
                    k not in ("episode_return", "episode_length") else jnp.zeros(s.shape, s.dtype))
                for k, s in info_s.items()}
        if probe is None:
            probe = {k: jnp.zeros(s.shape, s.dtype) for k, s in probe_s.items()}
        false = jnp.zeros((self.num_envs,), bool)
        return EnvState(inner=probe, obs=obs, reward=jnp.zeros((self.num_envs,), jnp.float32),
                        terminated=false, truncated=false, final_obs=obs, info=info)

    def step_batch(self, state: EnvState, action: jax.Array) -> EnvState:
        obs_s, info_s, probe_s = self._shapes()
        n = self.num_envs
        b = jax.ShapeDtypeStruct((n,), jnp.bool_)
        shapes = (obs_s, obs_s, jax.ShapeDtypeStruct((n,), jnp.float32), b, b, info_s, probe_s)
        obs, final_obs, reward, term, trunc, info, probe = io_callback(
            lambda a: self._guarded(self._step_host, a), shapes, action.astype(jnp.float32),
            ordered=True)
        return EnvState(inner=probe, obs=obs, reward=reward, terminated=term, truncated=trunc,
                        final_obs=final_obs, info=info)

    def begin_rollout_batch(self, state: EnvState) -> EnvState:
        return state

    def episode_metrics(self, info: dict[str, jax.Array], done: jax.Array) -> dict[str, jax.Array]:
        """Host-only scalars of one rollout ([T, N] inputs): finished-episode means of the env's
        episode info (e.g. PyFlyt's `num_targets_reached` as `episode_num_targets_reached`),
        crashed episodes, worker restarts so far."""
        out = {}
        for k in self.info_keys:
            v = info[f"episode_{k}"]
            m = (done & jnp.isfinite(v)).astype(jnp.float32)
            out[f"episode_{k}"] = jnp.where(m.sum() > 0, jnp.where(m > 0, v, 0.0).sum()
                                            / jnp.maximum(m.sum(), 1.0), jnp.nan)
        out["crashed_episodes"] = info["crashed"].sum()
        out["worker_restarts"] = info["restarts"][-1, 0]
        return out
