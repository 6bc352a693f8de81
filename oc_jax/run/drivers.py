"""The two drivers the host loop (oc_jax/run/loop.py) runs: compiled device chunks, host stepping.

* `DeviceDriver` -- `init` and `train_chunk` of oc_jax/core/train.py, vmapped over B elements
  (seeds, or seeds x hyper-parameter settings in a sweep) and compiled once on the (seed, env)
  mesh of oc_jax/run/sharding.py (`compile_program`). A loop step is one compiled chunk of
  `chunk_iterations` updates; checkpoints count chunks.
* `HostDriver` -- the same training program for one seed, its env a gymnasium / PyFlyt pool on the
  host stepped from inside the program (oc_jax/run/host_train.py, oc_jax/envs/host_env.py). A
  loop step is one update (so a signal or a non-finite loss is acted on after the update that saw
  it); checkpoints count updates and are written every
  `checkpoint_every * chunk_iterations` updates.

Both implement `loop.Driver`: `check` (cheap, before any folder exists), `start` / `restore`
(compile; run by the loop in a worker thread), `chunk`, `save`, `summary`, `close`. Both write the
one checkpoint schema of oc_jax/run/checkpoint.py (agent, learner, driver extras): the device
driver's extras are its env states (`save_device` / `restore_device`), the host driver's its pool's
replay record (oc_jax/run/host_train.py).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.core.config import Config
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.registry import check_config, is_host_env
from oc_jax.run import checkpoint, host_train, sharding
from oc_jax.run.host_train import check_host_config
from oc_jax.run.loop import finite_by_seed


class Program(NamedTuple):
    """One compiled batch program: `init(keys, hp)` and `chunk(state, hp)`, vmapped over B elements
    (seeds, or seeds x hyper-parameter settings in a sweep); `chunk` donates its state."""

    trainer: Any
    init: Any  # (keys, hp) -> state; host inputs are placed on the mesh
    chunk: Any  # compiled (state, hp) -> (state, metrics); hp as from `sharded.place_hp`
    params_finite: Any  # params [B, ...] -> [B] bool
    abstract_state: Any  # ShapeDtypeStructs with their mesh shardings (a checkpoint restore target)
    compile_seconds: float
    mesh: Any = None  # the jax.sharding.Mesh (seed, env) the batch lives on
    sharded: Any = None  # the sharding.ShardedTrainer (place / place_hp / shardings)


def compile_program(config: Config, keys: jax.Array, hp: Any, hp_batched: bool = False) -> Program:
    """Trace and compile `init` and `train_chunk` for keys [B] and hp (leaves [B] if hp_batched).

    The B elements and each element's envs are split over the devices of `config.devices`
    (`sharding.make_mesh`; a `ShardingError` says which sizes work). Thread-safe, so a sweep can
    compile several static shapes at once.

    The chunk, the longer compile, is traced first; then the init program (env reset, orthogonal
    inits) is traced and compiled in a second thread
    while XLA compiles the chunk: XLA compiles release the GIL, so on a 2-core CPU the two overlap
    and the init's tracing is off the critical path (the programs and their numbers are
    unchanged)."""
    t0 = time.perf_counter()
    trainer = make_train(config)
    mesh = sharding.make_mesh(int(np.shape(keys)[0]), config.num_envs, config.devices)
    sharded = sharding.shard_trainer(trainer, mesh, hp_batched)
    abstract = sharded.abstract(keys, hp)
    chunk_lowered = sharded.lower_chunk(abstract, hp)
    init_join = _in_thread(lambda: sharded.compile_init(keys, hp))
    chunk_c = chunk_lowered.compile()
    init_c = init_join()
    params_finite = jax.jit(jax.vmap(lambda p: jnp.all(jnp.stack(
        [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(p)]))),
        out_shardings=jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
    return Program(trainer, init_c, chunk_c, params_finite, abstract, time.perf_counter() - t0,
                   mesh, sharded)


def _in_thread(fn: Any) -> Any:
    """Start fn() in a daemon thread (so an interrupted compile never holds the interpreter
    open); returns a function that waits for it and returns its result or re-raises its error."""
    out: dict[str, Any] = {}

    def target() -> None:
        try:
            out["value"] = fn()
        except BaseException as e:  # noqa: BLE001  (handed to the joining thread)
            out["error"] = e

    t = threading.Thread(target=target, name="oc-jax-compile-init", daemon=True)
    t.start()

    def join() -> Any:
        t.join()
        if "error" in out:
            raise out["error"]
        return out["value"]

    return join


def save_device(out: Path, step: int, state: Any, meta: dict[str, Any]) -> None:
    """Checkpoint `step` of the device driver's vmapped `TrainState` [B, ...]: the common items
    (`checkpoint.train_items`), its env states the driver's extras."""
    checkpoint.save(out, step, checkpoint.train_items(state, {"env_state": state.actor.env_state}),
                    {"driver": "device", "step": step, **meta})


def restore_device(out: Path, target: Any) -> tuple[Any, dict[str, Any]]:
    """The device driver's `TrainState` of the latest checkpoint of `out`, restored into `target`
    (its abstract state; leaves with shardings are placed on them) -> (state, meta with "step").
    A checkpoint written before the schema is read by the legacy reader (its whole `TrainState`)."""
    if checkpoint.is_legacy(checkpoint.read_meta(out)):
        state, meta = checkpoint.restore_legacy(out, target)
        return state, {**meta, "step": meta["chunk"]}
    extras = {"env_state": target.actor.env_state}
    items, meta = checkpoint.restore(out, checkpoint.train_items(target, extras))
    return checkpoint.train_state(target, items, items[checkpoint.EXTRAS]["env_state"]), meta


class DeviceDriver:
    """Seeds (or a sweep group's cells) vmapped in one compiled program on the device mesh.

    keys [B], hp (leaves [B] if `hp_batched`) default to `config`'s seeds and hyper-parameters;
    `seeds` names the B elements; `program` may be compiled ahead (a sweep compiles in threads)."""

    unit = "chunk"
    stop_scale = 1

    def __init__(self, config: Config, keys: jax.Array | None = None, hp: Any = None,
                 hp_batched: bool = False, seeds: list[int] | None = None,
                 program: Program | None = None):
        self.config = config
        self.seeds = seeds if seeds is not None else list(range(config.seed, config.seed + config.num_seeds))
        self.keys = keys if keys is not None else seed_keys(config.seed, config.num_seeds)
        self.hp = hp if hp is not None else config.hparams()
        self.hp_batched, self.program = hp_batched, program
        self.n_chunks = config.num_iterations // config.chunk_iterations
        self.steps_per_chunk = config.chunk_iterations * config.horizon
        self.checkpoint_every = config.checkpoint_every
        self.desc = f"{config.env} {config.num_options}opt x{len(self.seeds)}"
        self.title = f"{config.env}, {config.num_options} option(s), {len(self.seeds)} seed(s)"
        self.compile_seconds = 0.0
        self.mesh = None

    def check(self, out: Path | None) -> None:
        self.mesh = sharding.make_mesh(len(self.seeds), self.config.num_envs, self.config.devices)
        if out is not None:
            checkpoint.check_config(checkpoint.read_meta(out), self.config, out)

    def compile(self) -> Program:
        """Compile the program (once; thread-safe across drivers) -> it."""
        if self.program is None:
            self.program = compile_program(self.config, self.keys, self.hp, self.hp_batched)
        self.mesh = self.program.mesh
        self.compile_seconds = self.program.compile_seconds
        self._hp = self.program.sharded.place_hp(self.hp)
        return self.program

    def start(self) -> Any:
        program = self.compile()
        return jax.block_until_ready(program.init(self.keys, self.hp))

    def restore(self, out: Path) -> tuple[Any, dict[str, Any]]:
        program = self.compile()
        state, meta = restore_device(out, program.abstract_state)  # onto the mesh shardings
        return program.sharded.place(state), meta

    def chunk(self, state: Any) -> tuple[Any, dict[str, np.ndarray], dict[str, np.ndarray]]:
        state, metrics = self.program.chunk(state, self._hp)
        metrics = sharding.fetch(metrics)  # replicated: every process has them all
        return state, metrics, finite_by_seed(metrics, sharding.fetch(self.program.params_finite(
            state.params)))

    def save(self, out: Path, step: int, state: Any, meta: dict[str, Any]) -> None:
        save_device(out, step, state, {"env_steps": step * self.steps_per_chunk, **meta})

    def summary(self, start: int, resumed: bool) -> dict[str, Any]:
        return {"devices": int(self.mesh.devices.size), "mesh": sharding.mesh_shape(self.mesh),
                "processes": jax.process_count(), "resumed_from_chunk": start if resumed else None}

    def close(self) -> None:
        pass


class HostDriver:
    """One seed on a host-stepped env (gym:, pyflyt:): oc_jax/run/host_train.py's program over the
    env pool; `env` replaces the config's `HostVecEnv` (tests)."""

    unit = "update"

    def __init__(self, config: Config, env: Any | None = None):
        check_host_config(config)
        self.config, self._env = config, env
        self.seeds = [config.seed]
        self.n_chunks = config.num_iterations
        self.steps_per_chunk = config.horizon
        self.checkpoint_every = config.checkpoint_every * config.chunk_iterations
        self.stop_scale = config.chunk_iterations
        self.desc = f"{config.env} {config.num_options}opt (host)"
        self.title = f"{config.env}, {config.num_options} option(s), 1 seed (host)"
        self.compile_seconds = 0.0
        self.program: host_train.HostProgram | None = None
        self.pool: Any = None
        self.hp = config.hparams()
        self.timings = {"acting": 0.0, "update": 0.0}  # seconds, split at the last env step
        self._params_finite = jax.jit(lambda p: jnp.all(jnp.stack(
            [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(p)]))[None])

    def check(self, out: Path | None) -> None:
        t0 = time.perf_counter()
        if out is not None:
            checkpoint.check_config(checkpoint.read_meta(out), self.config, out)
        self.pool = self._env if self._env is not None else host_train.make_pool(self.config)
        self.program = host_train.host_program(self.config, self.pool)  # traced at first call
        self._build_s = time.perf_counter() - t0

    def _run(self, fn: Any, *args: Any) -> Any:
        """fn(*args) of the program; an exception inside an env callback is re-raised as itself."""
        try:
            return jax.block_until_ready(fn(*args))
        except Exception:
            err = self.program.env.error
            if err is not None:
                raise err from None
            raise

    def start(self) -> Any:
        t0 = time.perf_counter()
        self.program.env.attach(self.pool)
        state = self._run(self.program.init, seed_keys(self.config.seed, 1)[0], self.hp)
        self._step = host_train.compile_iteration(self.program, state, self.hp)  # ahead, counted
        self.compile_seconds = self._build_s + time.perf_counter() - t0
        self._iteration = int(state.iteration)
        return state

    def restore(self, out: Path) -> tuple[Any, dict[str, Any]]:
        t0 = time.perf_counter()
        self.program.env.attach(self.pool)
        state, meta = host_train.restore(self.program, out, self.config)
        self._step = host_train.compile_iteration(self.program, state, self.hp)
        self.compile_seconds = self._build_s + time.perf_counter() - t0
        self._iteration = int(state.iteration)
        return state, {**meta, "step": self._iteration}

    def chunk(self, state: Any) -> tuple[Any, dict[str, np.ndarray], dict[str, np.ndarray]]:
        env = self.program.env
        t0 = env.last_step_end = time.perf_counter()
        state, metrics = self._run(self._step, state, self.hp)
        metrics = jax.device_get(metrics)
        t1 = time.perf_counter()
        self.timings["acting"] += env.last_step_end - t0
        self.timings["update"] += t1 - env.last_step_end
        self._iteration = int(state.iteration)
        metrics = {k: np.asarray(v)[None, None] for k, v in metrics.items()}
        return state, metrics, finite_by_seed(metrics, np.asarray(self._params_finite(state.params)))

    def save(self, out: Path, step: int, state: Any, meta: dict[str, Any]) -> None:
        assert step == int(state.iteration)
        host_train.save(self.program, out, state, meta)

    def summary(self, start: int, resumed: bool) -> dict[str, Any]:
        c = self.config
        done_steps = (self._iteration - start) * c.horizon
        act_s, upd_s = self.timings["acting"], self.timings["update"]
        return {"resumed_from_update": start if resumed else None,
                "host": {"vector": c.host_vector, "num_envs": c.num_envs,
                         "acting_seconds": round(act_s, 2), "update_seconds": round(upd_s, 2),
                         "acting_steps_per_second": round(done_steps / max(act_s, 1e-9), 1),
                         "worker_restarts": self.pool.restarts,
                         "env_versions": host_train.env_versions(c.env)}}

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()


def make_driver(config: Config) -> DeviceDriver | HostDriver:
    """The driver for `config.env`: gym:/pyflyt: envs are stepped on the host, the rest on device
    (a config whose env or physics the registry lacks: ConfigError, before any folder)."""
    check_config(config)
    return HostDriver(config) if is_host_env(config.env) else DeviceDriver(config)
