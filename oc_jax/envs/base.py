"""The on-device environment interface (Brax's `Env`/`State`/`Wrapper` model) and its wrappers.

An `Env` is a pair of pure functions on one (unbatched) environment: `reset(rng) -> EnvState` and
`step(state, action) -> EnvState`. `EnvState` keeps **termination and truncation apart** and carries
`final_obs`, the true s_{t+1} of the last step, which differs from `obs` only when the episode just
ended and the state was auto-reset. The wrappers here own the episode bookkeeping:

* `TimeLimit`      -- truncates (never terminates) after `episode_length` steps;
* `AutoReset`      -- on termination or truncation, resets with a *fresh* random key (unlike brax's
                      `AutoResetWrapper`, which replays a cached first state), keeping `final_obs`;
                      `pooled=True` (config `reset_pool`) draws the fresh states once per rollout
                      (`begin_rollout`) instead of computing a reset on every step;
* `EpisodeStats`   -- running return/length, and the finished episode's values on its last step.

Batching over envs is `Env.reset_batch` / `step_batch` (`jax.vmap` of the per-env functions, except
for the host pool of oc_jax/envs/host_env.py); over seeds the caller vmaps.

What an env can show is its own to say: `Env.physics(state)` gives the physics quantities of a state
that evaluation records (e.g. MuJoCo's qpos and qvel), and `RenderSpec` (`Env.render_spec`; without
building the env, `registry.render_spec(name)`) says how to draw them: the MuJoCo model and camera,
a 3-D trajectory, or the option timeline, and which named quantities go into an evaluation's trace.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class EnvState:
    """State of one environment after `reset` or `step`.

    inner:       backend state (e.g. a brax `State` holding the MJX `mjx.Data`).
    obs:         [obs_dim] observation the agent acts on next (a new episode's first one after reset).
    reward:      [] reward of the last step.
    terminated:  [] bool, the last step reached a terminal state (no bootstrap).
    truncated:   [] bool, the last step hit a time limit (bootstrap from `final_obs`).
    final_obs:   [obs_dim] true s_{t+1} of the last step (== obs unless the episode ended).
    info:        dict of wrapper bookkeeping (step counter, reset key, episode statistics).
    """

    inner: Any
    obs: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    final_obs: jax.Array
    info: dict = struct.field(default_factory=dict)

    @property
    def done(self) -> jax.Array:
        return self.terminated | self.truncated


@dataclasses.dataclass(frozen=True)
class RenderSpec:
    """What an env can show of an evaluation episode, and how (shared by every engine of a task).

    draw:        "mujoco" (frames of `model` posed at the recorded `qpos`), "trajectory" (the 3-D path
                 of `position` with the episode's `targets`) or "timeline" (the option timeline and
                 the named quantities, for envs with nothing else to draw);
    model:       () -> (mujoco.MjModel, seconds of simulated time per env step), for "mujoco";
                 loaded only when called (the spec itself is cheap);
    camera:      MuJoCo camera settings: ("track_body", id) or ("lookat", (x, y, z)), "distance",
                 "elevation", "azimuth" (missing ones: the model's own framing);
    quantities:  (name, physics field, index) of the scalars written per step to trace.csv;
    panels:      the quantities the option timeline plots;
    per_episode: physics fields recorded once per episode, at its first step (e.g. waypoints).
    """

    draw: str = "timeline"
    model: Callable[[], tuple[Any, float]] | None = None
    camera: tuple[tuple[str, Any], ...] = ()
    quantities: tuple[tuple[str, str, int], ...] = ()
    panels: tuple[str, ...] = ()
    per_episode: tuple[str, ...] = ()

    @property
    def suffixes(self) -> tuple[str, ...]:
        """The files `oc-jax render` can write: a video of MuJoCo frames, else a figure."""
        return (".gif", ".mp4") if self.draw == "mujoco" else (".png", ".pdf")

    def default_name(self, episode: int) -> str:
        """`oc-jax render`'s file name for evaluation episode `episode` (in the eval folder)."""
        return {"mujoco": f"episode{episode}.gif", "trajectory": f"episode{episode}_trajectory.png",
                "timeline": f"episode{episode}_timeline.png"}[self.draw]


DRAW_KINDS = ("mujoco", "trajectory", "timeline")  # RenderSpec.draw


class Env(abc.ABC):
    """A single environment as pure functions; actions are expected in [action_low, action_high]."""

    @abc.abstractmethod
    def reset(self, rng: jax.Array) -> EnvState: ...

    @abc.abstractmethod
    def step(self, state: EnvState, action: jax.Array) -> EnvState: ...

    @property
    @abc.abstractmethod
    def observation_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def action_size(self) -> int: ...

    @property
    def action_low(self) -> float:
        return -1.0

    @property
    def action_high(self) -> float:
        return 1.0

    @property
    def unwrapped(self) -> Env:
        return self

    def begin_rollout(self, state: EnvState) -> EnvState:
        """Called once per env before each rollout (by `rollout.rollout`); identity unless a
        wrapper prepares something per rollout (`AutoReset(pooled=True)` draws its reset states)."""
        return state

    def step_and_reset(self, state: EnvState, action: jax.Array, rng: jax.Array,
                       ends: jax.Array | bool = False) -> tuple[EnvState, EnvState]:
        """(step(state, action), reset(rng)): the pair the per-step auto-reset computes, which reads
        the fresh state only where the episode ends: where the step terminates or truncates, or
        `ends` (bool [], a truncation decided by a wrapper above, e.g. `TimeLimit`) holds.

        Here both calls; an env may compute both at once (the C engine: one host callback, one exit
        from the compiled loop, instead of two) and leave the fresh state unspecified (any value,
        still a function of the inputs) where the episode goes on. Where it ends, the result must
        equal the two calls."""
        return self.step(state, action), self.reset(rng)

    # -- the batch of N envs the acting loop steps (leaves [N, ...]) ---------------------------
    # `jax.vmap` of the per-env functions here; an env that is a batch itself (the host pool,
    # oc_jax/envs/host_env.py) overrides these three.
    def reset_batch(self, rng: jax.Array, n: int) -> EnvState:
        """N envs reset from one key: `reset` vmapped over split(rng, n)."""
        return jax.vmap(self.reset)(jax.random.split(rng, n))

    def step_batch(self, state: EnvState, action: jax.Array) -> EnvState:
        """state [N], action [N, A] -> state [N]."""
        return jax.vmap(self.step)(state, action)

    def begin_rollout_batch(self, state: EnvState) -> EnvState:
        return jax.vmap(self.begin_rollout)(state)

    # -- what the env can show (evaluation, traces, rendering) --------------------------------
    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        """Physics quantities of one env's state ({field: array}, e.g. MuJoCo's qpos [nq] and qvel
        [nv]) that evaluation records per step; {} for an env with none."""
        return {}

    def physics_batch(self, state: EnvState) -> dict[str, jax.Array]:
        """`physics` of N envs ({field: [N, ...]})."""
        return jax.vmap(self.physics)(state)

    @property
    def render_spec(self) -> RenderSpec:
        """How evaluation episodes of this env are drawn (`RenderSpec`); the option timeline here."""
        return RenderSpec()

    # env-specific per-step values the rollout logs (`StepLog.info`) and their per-update metrics
    log_info_keys: tuple[str, ...] = ()

    def episode_metrics(self, info: dict[str, jax.Array], done: jax.Array) -> dict[str, jax.Array]:
        """Scalars from one rollout's `StepLog.info` ({key: [T, N]}) and done [T, N]; none here."""
        return {}


class Wrapper(Env):
    def __init__(self, env: Env):
        self.env = env

    def reset(self, rng: jax.Array) -> EnvState:
        return self.env.reset(rng)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return self.env.step(state, action)

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def action_low(self) -> float:
        return self.env.action_low

    @property
    def action_high(self) -> float:
        return self.env.action_high

    @property
    def unwrapped(self) -> Env:
        return self.env.unwrapped

    def begin_rollout(self, state: EnvState) -> EnvState:
        return self.env.begin_rollout(state)

    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        return self.env.physics(state)

    @property
    def render_spec(self) -> RenderSpec:
        return self.env.render_spec

    # step_and_reset: `Env`'s two calls (right for any wrapper); a wrapper whose step and reset
    # are its inner env's plus its own bookkeeping passes the pair through, adding to `ends` the
    # truncations it decides (TimeLimit).


def initial_state(inner: Any, obs: jax.Array) -> EnvState:
    """EnvState right after a backend reset: zero reward, not done, final_obs = obs."""
    false = jnp.zeros((), dtype=bool)
    return EnvState(inner=inner, obs=obs, reward=jnp.zeros((), jnp.float32), terminated=false,
                    truncated=false, final_obs=obs, info={})


class TimeLimit(Wrapper):
    """Truncate after `episode_length` steps; a step that terminates is never also a truncation."""

    def __init__(self, env: Env, episode_length: int):
        super().__init__(env)
        self.episode_length = episode_length

    def _after_reset(self, s: EnvState) -> EnvState:
        return s.replace(info={**s.info, "steps": jnp.zeros((), jnp.int32)})

    def _after_step(self, state: EnvState, s: EnvState) -> EnvState:
        steps = state.info["steps"] + 1
        truncated = (s.truncated | (steps >= self.episode_length)) & ~s.terminated
        return s.replace(truncated=truncated, info={**s.info, "steps": steps})

    def reset(self, rng: jax.Array) -> EnvState:
        return self._after_reset(self.env.reset(rng))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return self._after_step(state, self.env.step(state, action))

    def step_and_reset(self, state: EnvState, action: jax.Array, rng: jax.Array,
                       ends: jax.Array | bool = False) -> tuple[EnvState, EnvState]:
        ends = ends | (state.info["steps"] + 1 >= self.episode_length)  # this step truncates
        s, fresh = self.env.step_and_reset(state, action, rng, ends)
        return self._after_step(state, s), self._after_reset(fresh)


class AutoReset(Wrapper):
    """Reset with a fresh random key when an episode ends; keep the true s_{t+1} in `final_obs`.

    The reset is computed every step and selected with `jnp.where` (under `vmap` a `lax.cond` would
    run both branches anyway). `reward`, `terminated`, `truncated` and `final_obs` describe the step
    that was taken; `obs`, `inner` and the inner wrappers' info belong to the new episode.

    pooled=True: the per-step reset is replaced by one fresh reset state per env drawn in
    `begin_rollout` (so once per rollout instead of once per step; `experiments/bench/autoreset.py`
    measures what the per-step reset costs). Every episode still
    starts from a fresh random state, except that two episodes of one env that both *start* inside
    the same rollout share their initial state (rollouts shorter than the episodes: never).
    """

    def __init__(self, env: Env, pooled: bool = False):
        super().__init__(env)
        self.pooled = pooled

    def _fresh(self, key: jax.Array) -> dict:
        s = self.env.reset(key)
        return {"inner": s.inner, "obs": s.obs, "info": s.info}

    def reset(self, rng: jax.Array) -> EnvState:
        rng, key = jax.random.split(rng)
        s = self.env.reset(key)
        info = {**s.info, "reset_rng": rng}
        if self.pooled:  # a fresh state ready even if stepped without begin_rollout
            rng, key = jax.random.split(rng)
            info.update(reset_rng=rng, reset_pool=self._fresh(key))
        return s.replace(info=info)

    def begin_rollout(self, state: EnvState) -> EnvState:
        state = self.env.begin_rollout(state)
        if not self.pooled:
            return state
        rng, key = jax.random.split(state.info["reset_rng"])
        return state.replace(info={**state.info, "reset_rng": rng, "reset_pool": self._fresh(key)})

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        info = dict(state.info)
        pool = info.pop("reset_pool", None)
        rng = info.pop("reset_rng")
        if self.pooled:
            s = self.env.step(state.replace(info=info), action)
            fresh = pool
        else:  # the step and the fresh reset as one pair (one host callback on the C engine)
            rng, key = jax.random.split(rng)
            s, f = self.env.step_and_reset(state.replace(info=info), action, key)
            fresh = {"inner": f.inner, "obs": f.obs, "info": f.info}
        done = s.done

        def pick(a, b):
            return jnp.where(jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim)), a, b)

        inner = jax.tree.map(pick, fresh["inner"], s.inner)
        new_info = {k: pick(fresh["info"][k], v) if k in fresh["info"] else v
                    for k, v in s.info.items()}
        new_info["reset_rng"] = rng
        if self.pooled:
            new_info["reset_pool"] = pool
        return s.replace(inner=inner, obs=pick(fresh["obs"], s.obs), final_obs=s.obs, info=new_info)


class EpisodeStats(Wrapper):
    """Track the undiscounted return and length of the running episode.

    After each step `info["episode_return"]` / `info["episode_length"]` hold the values *including*
    this step; when `done` they are the finished episode's totals, and the next step starts from zero.
    """

    def reset(self, rng: jax.Array) -> EnvState:
        s = self.env.reset(rng)
        return s.replace(info={**s.info, "episode_return": jnp.zeros((), jnp.float32),
                               "episode_length": jnp.zeros((), jnp.int32)})

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        info = dict(state.info)
        ret, length = info.pop("episode_return"), info.pop("episode_length")
        was_done = state.done
        ret = jnp.where(was_done, 0.0, ret)
        length = jnp.where(was_done, 0, length)
        s = self.env.step(state.replace(info=info), action)
        return s.replace(info={**s.info, "episode_return": ret + s.reward,
                               "episode_length": length + 1})


def wrap(env: Env, episode_length: int, reset_pool: bool = False) -> Env:
    """The standard stack: time limit inside, fresh auto-reset, episode statistics outside."""
    return EpisodeStats(AutoReset(TimeLimit(env, episode_length), pooled=reset_pool))
