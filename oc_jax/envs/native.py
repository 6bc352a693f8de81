"""The MuJoCo C engine inside the compiled program: a Gymnasium v5 task stepped by `mujoco.mj_step`
through one `jax.pure_callback` per batch.

`NativeEnv(task)` is an `Env` whose step is a pure function of (physics state, action):

* the physics state lives in the `EnvState` pytree losslessly: MuJoCo's float64 state
  (`mj_getState` with `mjSTATE_FULLPHYSICS | mjSTATE_WARMSTART`: time, qpos, qvel, act, plugin
  state and the solver's warm start, so stepping from it reproduces Gymnasium's persistent `MjData`
  bit for bit), followed by the task's `track` quantity of that state (the position whose change is
  the forward velocity, which Gymnasium reads from the persistent data before stepping), viewed as
  uint32 pairs (`inner` [2 * (state size + track size)] uint32);
* `step` calls `jax.pure_callback(..., vmap_method="broadcast_all")`: under `vmap` (envs, seeds,
  hyper-parameters) the callback receives the whole batch at once. For each env it sets the state
  and `ctrl`, runs `mj_step(m, d, nstep=frame_skip)` (then `mj_rnePostConstraint`, as Gymnasium's
  `MujocoEnv` does, where the task reads `cfrc_ext`) and reads the state back; the task's reward,
  termination and observation (`oc_jax.envs.tasks`) are then computed for the whole batch in numpy
  float64 -- Gymnasium's own arithmetic -- and handed back in float32;
* `reset` draws the reset noise with JAX (from the key) and a callback builds the state as
  Gymnasium's `reset` does: `mj_resetData`, qpos = init_qpos + noise, qvel = init_qvel + noise,
  `mj_forward`;
* `step_and_reset` (the auto-reset's per-step pair, `base.Env.step_and_reset`) does both in one
  callback, so a training step leaves the compiled loop once, not twice, and runs the reset's
  `mj_forward` only for the envs whose episode ends at that step;
* every callback takes one uint32 array and returns one (`pack` / `unpack`: the float32 operands
  and results travel bit-cast, losslessly, beside the state): jax hands each operand of a
  `pure_callback` to Python through its own `device_put`, which cost more than the physics of
  8 Walker2d envs once a call had four operands (docs/benchmarks.md).

The callback depends on nothing but its inputs (each call takes scratch `MjData` from a pool, so
concurrent calls never share one), which is what makes it sound under jit, vmap and sharding.
A batch is split over threads (`mj_step` runs without the GIL; the calling thread steps the first
part, a pool of `threads - 1` the others) when each thread gets at least
`POOL_MIN_WORK_S` of physics: the engine times one env step of its model when it is built
(`step_cost_s`), so Walker2d-v5's 8 training envs go to 2 threads and InvertedPendulum-v5's 8 stay on
one (a part of a callback this short loses more to the hand-over than it gains; experiments/bench/
engines.py `--parts threads`). The thread count is `OC_JAX_NATIVE_THREADS` (default: the CPU count,
at most 8); `OC_JAX_NATIVE_THREADS_FROM=N` replaces the rule by a fixed batch size. Which envs a
thread steps never changes a bit of the result. Under sharding over several CPU devices XLA runs a
host callback on one device, so the stepping is not split over the mesh (results are unchanged).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.envs.base import Env, EnvState, RenderSpec, initial_state
from oc_jax.envs.tasks import Task, bound, load_model, render_spec


def _f64_to_u32(x: np.ndarray) -> np.ndarray:
    """[..., n] float64 -> [..., 2n] uint32 (the same bytes)."""
    x = np.ascontiguousarray(x, np.float64)
    return x.view(np.uint32).reshape(x.shape[:-1] + (2 * x.shape[-1],))


def pack(*parts: jax.Array) -> jax.Array:
    """float32 / uint32 / bool arrays [..., n_i] -> one [..., sum n_i] uint32 (the same bits; bools
    as 0 / 1)."""
    def u32(x: jax.Array) -> jax.Array:
        if x.dtype == jnp.uint32:
            return x
        if x.dtype == jnp.bool_:
            return x.astype(jnp.uint32)
        return jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.uint32)
    return jnp.concatenate([u32(x) for x in parts], axis=-1)


def unpack(x: jax.Array, layout: tuple[tuple[int, Any], ...]) -> list[jax.Array]:
    """The inverse of `pack`: [..., sum n_i] uint32 and ((n_i, dtype_i), ...) -> the parts, each
    [..., n_i] (`n_i` = 0: a scalar part [...])."""
    out, at = [], 0
    for n, dtype in layout:
        width = max(n, 1)
        v = x[..., at:at + width]
        at += width
        if dtype == jnp.bool_:
            v = v != 0
        elif dtype != jnp.uint32:
            v = jax.lax.bitcast_convert_type(v, dtype)
        out.append(v[..., 0] if n == 0 else v)
    return out


def _np_pack(*parts: np.ndarray) -> np.ndarray:
    """Host side of `pack`: float32 / uint32 / bool arrays [..., n_i] (a bool or float32 [...] as
    n_i = 1) -> [..., sum n_i] uint32."""
    def u32(x: np.ndarray) -> np.ndarray:
        if x.dtype == np.uint32:
            return x
        if x.dtype == np.bool_:
            return x.astype(np.uint32)
        return np.ascontiguousarray(x, np.float32).view(np.uint32)
    return np.concatenate([u32(x) for x in parts], axis=-1)


def _u32_to_f64(x: np.ndarray) -> np.ndarray:
    """[..., 2n] uint32 -> [..., n] float64 (the same bytes)."""
    x = np.ascontiguousarray(x, np.uint32)
    return x.view(np.float64).reshape(x.shape[:-1] + (x.shape[-1] // 2,))


POOL_MIN_WORK_S = 3e-4  # physics per thread per callback below which the pool loses (module doc)
THREADS_VAR, THREADS_FROM_VAR = "OC_JAX_NATIVE_THREADS", "OC_JAX_NATIVE_THREADS_FROM"


class ThreadSettingError(ValueError):
    """An `OC_JAX_NATIVE_THREADS*` environment variable that is not a whole number >= 1."""


def thread_settings() -> tuple[int, int | None]:
    """(thread count, fixed batch size from which the pool is used or None: by `step_cost_s`) from
    the environment (module docstring); raises `ThreadSettingError` naming the variable."""
    def read(name: str, default: int | None) -> int | None:
        raw = os.environ.get(name, "").strip()
        if not raw:
            return default
        try:
            value = int(raw)
        except ValueError:
            value = 0
        if not 1 <= value <= 2**31 - 1:
            raise ThreadSettingError(f"environment variable {name}: must be a whole number from 1 to "
                                     f"{2**31 - 1}, or unset (got {raw!r})")
        return value

    return read(THREADS_VAR, min(os.cpu_count() or 1, 8)), read(THREADS_FROM_VAR, None)


class NativeEngine:
    """Host side of `NativeEnv`: the model, a pool of scratch `MjData`, and the batched step/reset."""

    def __init__(self, task: Task, threads: int | None = None, threads_from: int | None = None):
        import mujoco  # start-up: MuJoCo, MuJoCo tasks only

        self.mujoco = mujoco
        self.task = task
        self.m = load_model(task)
        self.spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_WARMSTART)
        self.nstate = int(mujoco.mj_stateSize(self.m, self.spec))
        self.width = self.nstate + task.track_size  # float64 per env in the carry
        self.dt = float(self.m.opt.timestep * task.frame_skip)
        self.observe, self.track, self.reward = bound(task, self.m, np)
        lo, hi = self.m.actuator_ctrlrange[:, 0], self.m.actuator_ctrlrange[:, 1]
        self.ctrl_mid = ((hi + lo) / 2).astype(np.float32)
        self.ctrl_half = ((hi - lo) / 2).astype(np.float32)
        self.init_qpos = self.m.qpos0.copy()
        self.init_qvel = np.zeros(self.m.nv)
        env_threads, env_from = thread_settings()
        self.threads = threads if threads is not None else env_threads
        self.threads_from = threads_from if threads_from is not None else env_from  # None: by
        # `step_cost_s` (module docstring)
        self._pool: queue.SimpleQueue = queue.SimpleQueue()
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        d = mujoco.MjData(self.m)
        mujoco.mj_forward(self.m, d)
        self._shapes = {f: np.shape(getattr(d, f)) for f in task.fields}
        self.obs_size = int(self.observe({f: np.array(getattr(d, f))[None]
                                          for f in task.fields}).shape[-1])
        self.step_cost_s = 0.0  # one thread while it is measured
        if self.threads_from is None:
            self.step_cost_s = self._time_one_step()

    def _time_one_step(self) -> float:
        """CPU seconds of one env step of this model on one thread (the fastest of 8 batches of 4 envs
        after 4 warm-up batches, from the initial state: the frame skip's `mj_step`s and the step's
        own Python)."""
        n, nq, nv = 4, self.m.nq, self.m.nv
        state, _ = self.reset(np.zeros((n, nq), np.float32), np.zeros((n, nv), np.float32))
        ctrl = np.zeros((n, self.m.nu), np.float32)
        best = float("inf")
        for i in range(12):  # the first calls run on cold caches: the fastest of the later ones
            t = time.thread_time()  # this thread's CPU time: not the time other processes take
            state = self.step(state, ctrl)[0]
            if i >= 4:
                best = min(best, time.thread_time() - t)
        return best / n

    def chunks(self, n: int) -> int:
        """How many threads step a batch of n envs (1: the calling thread alone)."""
        if self.threads <= 1 or n < 2:
            return 1
        if self.threads_from is not None:
            return min(self.threads, n) if n >= self.threads_from else 1
        return max(1, min(self.threads, n, int(n * self.step_cost_s / POOL_MIN_WORK_S)))

    # --- scratch data -------------------------------------------------------------------------------
    def _data(self):
        try:
            return self._pool.get_nowait()
        except queue.Empty:
            return self.mujoco.MjData(self.m)

    def _map(self, fn, n: int) -> None:
        """fn(start, stop, data) over [0, n) in `chunks(n)` chunks, one per thread; each chunk gets
        its own scratch MjData."""
        k = self.chunks(n)
        if k <= 1:
            d = self._data()
            try:
                fn(0, n, d)
            finally:
                self._pool.put(d)
            return
        with self._lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(self.threads - 1,
                                                    thread_name_prefix="oc-jax-mujoco")
        bounds = [(i * n // k, (i + 1) * n // k) for i in range(k)]

        def run(b: tuple[int, int]) -> None:
            d = self._data()
            try:
                fn(b[0], b[1], d)
            finally:
                self._pool.put(d)

        # the calling thread steps the first chunk itself (one hand-off fewer per callback than
        # pool threads and a waiting caller; experiments/bench/engines.py --parts threads)
        rest = [self._executor.submit(run, b) for b in bounds[1:]]
        try:
            run(bounds[0])
        finally:
            for f in rest:
                f.result()

    def _alloc(self, n: int) -> dict[str, np.ndarray]:
        """Empty [n, ...] float64 arrays for the data fields the task reads."""
        return {f: np.empty((n,) + s) for f, s in self._shapes.items()}

    # --- the callbacks ---------------------------------------------------------------------------------
    def step(self, state: np.ndarray, ctrl: np.ndarray) -> tuple[np.ndarray, ...]:
        """state [..., 2W] uint32, ctrl [..., nu] float32 -> (state [..., 2W] uint32, obs [..., D]
        float32, reward [...] float32, terminated [...] bool)."""
        mj, m, spec, ns = self.mujoco, self.m, self.spec, self.nstate
        state = np.asarray(state)  # jax hands the callback jax Arrays: numpy before any reshape
        batch = state.shape[:-1]
        x = _u32_to_f64(state.reshape(-1, state.shape[-1]))
        u = np.asarray(ctrl, np.float64).reshape(-1, ctrl.shape[-1])
        n = x.shape[0]
        out = np.empty((n, self.width))
        q = self._alloc(n)
        fields, post, fs = self.task.fields, self.task.rne_post, self.task.frame_skip

        def work(lo: int, hi: int, d: Any) -> None:
            for i in range(lo, hi):
                mj.mj_setState(m, d, x[i, :ns], spec)
                d.ctrl[:] = u[i]
                mj.mj_step(m, d, nstep=fs)
                if post:
                    mj.mj_rnePostConstraint(m, d)
                mj.mj_getState(m, d, out[i, :ns], spec)
                for f in fields:
                    q[f][i] = getattr(d, f)

        self._map(work, n)
        reward, terminated = self.reward(q, x[:, ns:], u, self.dt)
        out[:, ns:] = self.track(q)
        obs = self.observe(q)
        return (_f64_to_u32(out).reshape(batch + (2 * self.width,)),
                obs.astype(np.float32).reshape(batch + (self.obs_size,)),
                np.asarray(reward, np.float32).reshape(batch),
                np.asarray(terminated, bool).reshape(batch))

    def reset(self, qpos_noise: np.ndarray, qvel_noise: np.ndarray) -> tuple[np.ndarray, ...]:
        """qpos_noise [..., nq], qvel_noise [..., nv] float32 -> (state [..., 2W] uint32, obs [..., D])."""
        mj, m, spec, ns = self.mujoco, self.m, self.spec, self.nstate
        batch = qpos_noise.shape[:-1]
        qp = self.init_qpos + np.asarray(qpos_noise, np.float64).reshape(-1, m.nq)
        qv = self.init_qvel + np.asarray(qvel_noise, np.float64).reshape(-1, m.nv)
        n = qp.shape[0]
        out = np.empty((n, self.width))
        q = self._alloc(n)
        fields = self.task.fields

        def work(lo: int, hi: int, d: Any) -> None:
            for i in range(lo, hi):
                mj.mj_resetData(m, d)
                d.qpos[:] = qp[i]
                d.qvel[:] = qv[i]
                mj.mj_forward(m, d)
                mj.mj_getState(m, d, out[i, :ns], spec)
                for f in fields:
                    q[f][i] = getattr(d, f)

        self._map(work, n)
        out[:, ns:] = self.track(q)
        obs = self.observe(q)
        return (_f64_to_u32(out).reshape(batch + (2 * self.width,)),
                obs.astype(np.float32).reshape(batch + (self.obs_size,)))

    # --- the packed callbacks (`pack` / `unpack`: one uint32 operand, one result) -------------------
    def _split(self, x: np.ndarray, *sizes: int) -> list[np.ndarray]:
        cuts = np.cumsum(sizes)[:-1]
        return np.split(np.asarray(x), cuts, axis=-1)

    def _step_out(self, out: tuple[np.ndarray, ...]) -> list[np.ndarray]:
        state, obs, reward, terminated = out
        return [state, obs, reward[..., None], terminated[..., None]]

    def step_packed(self, x: np.ndarray) -> np.ndarray:
        """[..., 2W + nu] (state, ctrl) -> [..., 2W + D + 2] (state, obs, reward, terminated)."""
        state, ctrl = self._split(x, 2 * self.width, self.m.nu)
        return _np_pack(*self._step_out(self.step(state, ctrl.view(np.float32))))

    def reset_packed(self, x: np.ndarray) -> np.ndarray:
        """[..., nq + nv] (qpos, qvel noise) -> [..., 2W + D] (state, obs)."""
        qp, qv = self._split(x, self.m.nq, self.m.nv)
        return _np_pack(*self.reset(qp.view(np.float32), qv.view(np.float32)))

    def step_reset_packed(self, x: np.ndarray) -> np.ndarray:
        """[..., 2W + nu + nq + nv + 1] (state, ctrl, reset noise, `ends`) -> [..., (2W + D + 2) +
        (2W + D)]: `step_packed`'s result, then the fresh reset of the envs whose episode ends here
        (the step terminates or `ends` != 0: a wrapper's truncation); zeros for the others, whose
        fresh state the auto-reset never reads (`base.Env.step_and_reset`)."""
        m, x = self.m, np.asarray(x)
        batch = x.shape[:-1]
        state, ctrl, qp, qv, ends = self._split(x.reshape(-1, x.shape[-1]), 2 * self.width, m.nu,
                                                m.nq, m.nv, 1)
        stepped = self._step_out(self.step(state, ctrl.view(np.float32)))
        fresh_state = np.zeros((len(state), 2 * self.width), np.uint32)
        fresh_obs = np.zeros((len(state), self.obs_size), np.float32)
        need = np.flatnonzero(stepped[3][:, 0] | (ends[:, 0] != 0))
        if need.size:
            fresh_state[need], fresh_obs[need] = self.reset(qp[need].view(np.float32),
                                                            qv[need].view(np.float32))
        out = _np_pack(*stepped, fresh_state, fresh_obs)
        return out.reshape(batch + out.shape[-1:])

    # --- views of a carried state (host side; tests, transfer) --------------------------------------------
    def qpos_qvel(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos [..., nq], qvel [..., nv] (float64) of carried states [..., 2W]."""
        x = _u32_to_f64(np.asarray(state))
        m = self.m
        return x[..., 1:1 + m.nq], x[..., 1 + m.nq:1 + m.nq + m.nv]  # after `time`

    def mj_state(self, state: np.ndarray) -> np.ndarray:
        """The MuJoCo state [..., nstate] (float64, `self.spec`) of carried states [..., 2W]."""
        return _u32_to_f64(np.asarray(state))[..., :self.nstate]


_ENGINES: dict[str, NativeEngine] = {}
_ENGINES_LOCK = threading.Lock()


def engine(task: Task) -> NativeEngine:
    """The process's one `NativeEngine` of `task` (its model loaded once)."""
    with _ENGINES_LOCK:
        if task.id not in _ENGINES:
            _ENGINES[task.id] = NativeEngine(task)
        return _ENGINES[task.id]


def reset_noise(task: Task, nq: int, nv: int, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Gymnasium's `reset_model` noise: qpos + U(-s, s); qvel + U(-s, s) or s * N(0, 1)."""
    k1, k2 = jax.random.split(rng)
    s = task.noise_scale
    qpos = jax.random.uniform(k1, (nq,), jnp.float32, -s, s)
    if task.qvel_noise == "normal":
        qvel = s * jax.random.normal(k2, (nv,), jnp.float32)
    else:
        qvel = jax.random.uniform(k2, (nv,), jnp.float32, -s, s)
    return qpos, qvel


class NativeEnv(Env):
    """A Gymnasium v5 task on MuJoCo's C engine (module docstring). Actions in [-1, 1] map to the
    actuators' ctrl range (mid + half_range * a)."""

    def __init__(self, task: Task):
        self.task = task
        self.engine = engine(task)

    def ctrl(self, action: jax.Array) -> jax.Array:
        """[A] action in [-1, 1] -> [A] float32 ctrl in the model's range."""
        e = self.engine
        return jnp.asarray(e.ctrl_mid) + jnp.asarray(e.ctrl_half) * action.astype(jnp.float32)

    def _call(self, fn, x: jax.Array, layout: tuple[tuple[int, Any], ...]) -> list[jax.Array]:
        width = sum(max(n, 1) for n, _ in layout)
        shape = jax.ShapeDtypeStruct(x.shape[:-1] + (width,), jnp.uint32)
        return unpack(jax.pure_callback(fn, shape, x, vmap_method="broadcast_all"), layout)

    def _layouts(self) -> tuple[tuple, tuple]:
        e = self.engine
        reset = ((2 * e.width, jnp.uint32), (e.obs_size, jnp.float32))
        return reset[:2] + ((0, jnp.float32), (0, jnp.bool_)), reset

    def reset(self, rng: jax.Array) -> EnvState:
        m = self.engine.m
        qpos_noise, qvel_noise = reset_noise(self.task, m.nq, m.nv, rng)
        inner, obs = self._call(self.engine.reset_packed, pack(qpos_noise, qvel_noise),
                                self._layouts()[1])
        return initial_state(inner, obs)

    def _stepped(self, state: EnvState, inner: jax.Array, obs: jax.Array, reward: jax.Array,
                 terminated: jax.Array) -> EnvState:
        return state.replace(inner=inner, obs=obs, final_obs=obs, reward=reward,
                             terminated=terminated, truncated=jnp.zeros((), bool))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        out = self._call(self.engine.step_packed, pack(state.inner, self.ctrl(action)),
                         self._layouts()[0])
        return self._stepped(state, *out)

    def step_and_reset(self, state: EnvState, action: jax.Array, rng: jax.Array,
                       ends: jax.Array | bool = False) -> tuple[EnvState, EnvState]:
        """The step and, where the episode ends (it terminates, or `ends`), a fresh reset from `rng`,
        in one callback (`base.Env.step_and_reset`; equal to `step` and `reset` there)."""
        m = self.engine.m
        qpos_noise, qvel_noise = reset_noise(self.task, m.nq, m.nv, rng)
        step_layout, reset_layout = self._layouts()
        *out, inner, obs = self._call(
            self.engine.step_reset_packed,
            pack(state.inner, self.ctrl(action), qpos_noise, qvel_noise,
                 jnp.reshape(jnp.asarray(ends, bool), (1,))),
            step_layout + reset_layout)
        return self._stepped(state, *out), initial_state(inner, obs)

    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        """qpos [nq], qvel [nv] (float32) of the carried float64 state, read in one callback per
        batch (evaluation only: training never calls it)."""
        m = self.engine.m

        def read(inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            qpos, qvel = self.engine.qpos_qvel(inner)
            return qpos.astype(np.float32), qvel.astype(np.float32)

        lead = state.inner.shape[:-1]
        shapes = (jax.ShapeDtypeStruct(lead + (m.nq,), jnp.float32),
                  jax.ShapeDtypeStruct(lead + (m.nv,), jnp.float32))
        qpos, qvel = jax.pure_callback(read, shapes, state.inner, vmap_method="broadcast_all")
        return {"qpos": qpos, "qvel": qvel}

    @property
    def render_spec(self) -> RenderSpec:
        return render_spec(self.task)

    @property
    def observation_size(self) -> int:
        return self.engine.obs_size

    @property
    def action_size(self) -> int:
        return int(self.engine.m.nu)
