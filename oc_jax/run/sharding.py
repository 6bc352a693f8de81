"""Devices and sharding: the (seed, env) device mesh and the sharded form of the pure trainer.

One code path for 1 and N devices (on one device the mesh is 1 x 1 and nothing is communicated).
The devices form a `jax.sharding.Mesh` with two axes:

* ``seed`` -- the vmapped seed (or seed x hyper-parameter) axis. Seeds are independent, so this
  axis is embarrassingly parallel: nothing is communicated except the per-chunk metrics.
* ``env``  -- the env axis of one run (data parallel). Env states, the rollout and each
  minibatch are split over it; parameters, optimizer states and normaliser statistics are
  replicated.

`layout` picks the mesh shape from the device count: as many devices as possible on the seed axis
(`gcd(num_seeds, devices)`), the rest on the env axis; `num_envs` must then be a multiple of the env
shards (else `ShardingError`, naming the counts that work). The trainer of `oc_jax/core/train.py` is
unchanged: `shard_trainer` vmaps it over seeds (`spmd_axis_name="seed"`) and `jax.jit`s it with
`NamedSharding` in/out shardings, so XLA's SPMD partitioner (GSPMD) runs the *same global program*
-- the same global minibatch permutation, the same per-option means over the global batch -- and
inserts the collectives itself. What it communicates per update, on the env axis only:

* one all-gather of the rollout batch (the flat [horizon] transitions, after the targets are fixed)
  so every env shard can take its slice of each globally-permuted minibatch (learner.update calls
  `shard_minibatches`, which constrains minibatches [M, B/M] to be split over ``env``);
* per minibatch, all-reduces of the partial loss sums, per-option sample counts and gradients
  (parameter-sized; the parameters and the Adam steps are then identical on every env shard);
* scalar all-reduces for the metrics (means over envs and samples).

Sharded and unsharded runs therefore agree to float rounding (sums are reduced in another order;
tests/test_sharding.py). Metrics leave the chunk replicated, so every process can read them.

Multi-host: `initialize_distributed()` (the CLI's `--distributed`) calls `jax.distributed.initialize`
before anything touches a device; then `jax.devices()` lists every process's devices, the same mesh
spans them, and host inputs are turned into global arrays with `jax.make_array_from_callback` (every
process computes the same keys). `is_main_process()` decides who writes metrics, summaries and plots.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import AxisType, Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from oc_jax.core.config import LEDGER, ConfigError
from oc_jax.core.learner import ENV_AXIS, SEED_AXIS


class ShardingError(ConfigError):
    """The seeds / envs cannot be split over the requested devices (one line, says what works)."""


# --- multi-host ----------------------------------------------------------------------------------
def initialize_distributed() -> None:
    """`jax.distributed.initialize()` for a multi-process (multi-host) run; call before any JAX work.

    Cluster launchers that JAX auto-detects (SLURM, Open MPI, mpi4py, Cloud TPU) need nothing else.
    Elsewhere set JAX_COORDINATOR_ADDRESS=host:port (process 0's address), and JAX_NUM_PROCESSES /
    JAX_PROCESS_ID (read here and passed on; JAX itself reads only the address).
    """
    kw: dict[str, Any] = {}
    for var, key in (("JAX_NUM_PROCESSES", "num_processes"), ("JAX_PROCESS_ID", "process_id")):
        if os.environ.get(var):
            try:
                kw[key] = int(os.environ[var])
            except ValueError:
                raise ShardingError(f"{var}: must be an integer (got {os.environ[var]!r})") from None
    try:
        jax.distributed.initialize(**kw)
    except (RuntimeError, ValueError) as e:  # no coordinator found, jax already running, ...
        raise ShardingError(f"--distributed: {' '.join(str(e).split())[:200]} (run under SLURM or Open "
                            "MPI, or set JAX_COORDINATOR_ADDRESS=host:port, JAX_NUM_PROCESSES and "
                            "JAX_PROCESS_ID)") from None


def is_main_process() -> bool:
    """Process 0 writes the run folder's metrics, summary, plot and TensorBoard files."""
    return jax.process_index() == 0


def any_process(flag: bool) -> bool:
    """True on every process if `flag` is true on any (a collective with several processes)."""
    if jax.process_count() == 1:
        return bool(flag)

    return bool(np.any(multihost_utils.process_allgather(np.asarray([bool(flag)]))))


# --- the mesh ------------------------------------------------------------------------------------
def resolve_devices(devices: int | str = "all") -> list[jax.Device]:
    """`"all"` -> every device (of every process); an int n -> the first n of them."""
    available = jax.devices()
    if devices == "all":
        return list(available)
    allowed = LEDGER["devices"].metadata["check"]  # the config field's own check (a direct call)
    if not allowed(devices):
        raise ShardingError(f"config field 'devices': must be {allowed.allowed} (got {devices!r})")
    if devices > len(available):
        raise ShardingError(f"config field 'devices': {devices} requested but only {len(available)} "
                            f"{available[0].platform} device(s) exist: use 'all' or 1..{len(available)}")
    if jax.process_count() > 1 and devices != len(available):
        raise ShardingError(f"config field 'devices': a multi-process run uses every device of every "
                            f"process: use 'all' (= {len(available)})")
    return list(available[:devices])


def _split(num_devices: int, num_seeds: int) -> tuple[int, int]:
    seed_shards = math.gcd(num_seeds, num_devices)
    return seed_shards, num_devices // seed_shards


def layout(num_devices: int, num_seeds: int, num_envs: int) -> tuple[int, int]:
    """(seed shards, env shards) for `num_devices`: seeds first (gcd), the rest over envs.

    Raises `ShardingError` when `num_envs` is not a multiple of the env shards, naming the device
    counts that work for these sizes and the seed / env counts that work for this device count.
    """
    seed_shards, env_shards = _split(num_devices, num_seeds)
    if num_envs % env_shards:
        ok = [n for n in range(1, num_devices + 1) if num_envs % _split(n, num_seeds)[1] == 0]
        raise ShardingError(
            f"cannot split num_seeds={num_seeds} x num_envs={num_envs} over {num_devices} devices: "
            f"{seed_shards} seed shard(s) leave {env_shards} env shards and num_envs is not a multiple "
            f"of {env_shards}; use num_seeds a multiple of {num_devices}, or num_envs a multiple of "
            f"{env_shards}, or devices in {ok}")
    return seed_shards, env_shards


def make_mesh(num_seeds: int, num_envs: int, devices: int | str | Sequence[jax.Device] = "all") -> Mesh:
    """The (seed, env) mesh for a sweep of `num_seeds` runs of `num_envs` envs each.

    `devices`: "all", a count, or an explicit device list. The env axis is the minor one, so the env
    shards of one run sit on neighbouring devices (the same host when possible).
    """
    devs = resolve_devices(devices) if isinstance(devices, (int, str)) else list(devices)
    shape = layout(len(devs), num_seeds, num_envs)
    try:
        return jax.make_mesh(shape, (SEED_AXIS, ENV_AXIS), axis_types=(AxisType.Auto,) * 2, devices=devs)
    except (ValueError, NotImplementedError):  # device subsets the topology-aware builder refuses
        return Mesh(np.asarray(devs).reshape(shape), (SEED_AXIS, ENV_AXIS),
                    axis_types=(AxisType.Auto,) * 2)


def mesh_shape(mesh: Mesh) -> dict[str, int]:
    return {SEED_AXIS: int(mesh.shape[SEED_AXIS]), ENV_AXIS: int(mesh.shape[ENV_AXIS])}


# --- shardings of the train state ----------------------------------------------------------------
def state_shardings(mesh: Mesh, state: Any, num_envs: int) -> Any:
    """NamedShardings for a (seed-vmapped) TrainState [B, ...].

    Per-env leaves -- under `actor` with shape [B, num_envs, ...]: env states, current options,
    the agent's observations, per-env return trackers -- are split over (seed, env); every other
    leaf (params, optimizer states, keys, counters, normaliser statistics) over seed only, i.e.
    replicated over the env shards. (Should a statistic happen to have num_envs entries too, it
    is split as well: GSPMD keeps the program's meaning, so that costs only a gather.)
    """

    def spec(path, x):
        per_env = (bool(path) and getattr(path[0], "name", None) == "actor" and len(x.shape) >= 2
                   and x.shape[1] == num_envs)
        return NamedSharding(mesh, P(SEED_AXIS, ENV_AXIS) if per_env else P(SEED_AXIS))

    return jax.tree_util.tree_map_with_path(spec, state)


def to_global(x: Any, sharding: Any) -> Any:
    """Host values (numpy / single-device arrays, identical on every process) -> global arrays."""
    def put(v, s):
        if isinstance(v, jax.Array) and v.sharding.is_equivalent_to(s, v.ndim):
            return v  # already placed (e.g. restored by orbax onto these shardings)
        v = np.asarray(v)
        return jax.make_array_from_callback(v.shape, s, lambda idx: v[idx])

    return jax.tree.map(put, x, sharding)


# --- the sharded trainer -------------------------------------------------------------------------
class ShardedTrainer(NamedTuple):
    """The trainer's `init` / `train_chunk`, vmapped over B runs (seeds, or seeds x hyper-parameter
    settings) and jitted over `mesh`. Inputs may be host values: the `place_*` functions and
    `compile_init`'s callable turn them into global arrays on the mesh.

    abstract(keys [B, 2], hp) -> the state's ShapeDtypeStructs, each with its mesh sharding
                                 (a restore target for `checkpoint.restore`)
    compile_init(keys, hp)    -> callable (keys, hp) -> sharded state
    lower_chunk(state, hp)    -> the chunk traced and lowered (`.compile()` -> compiled (state,
                                 hp) -> (state, metrics): state donated (and `state` may be
                                 `abstract(...)`), metrics replicated; hp from `place_hp`)
    compile_chunk(state, hp)  -> lower_chunk(state, hp).compile()
    init(keys, hp)            -> compile_init(keys, hp)(keys, hp)
    """

    mesh: Mesh
    trainer: Any
    hp_batched: bool
    abstract: Callable[[Any, Any], Any]
    shardings: Callable[[Any], Any]
    place: Callable[[Any], Any]
    place_hp: Callable[[Any], Any]
    place_keys: Callable[[Any], Any]
    compile_init: Callable[[Any, Any], Callable[[Any, Any], Any]]
    lower_chunk: Callable[[Any, Any], Any]
    compile_chunk: Callable[[Any, Any], Any]
    init: Callable[[Any, Any], Any]


# Tracing is serialised, XLA compiles are not: the init program compiles in a second thread while
# the chunk is traced (drivers.compile_program) and a sweep compiles several shapes at once, but
# tracing runs Python that is not thread-safe (flax builds each `nn.vmap` module class at trace
# time, and two threads doing so at once raised "dictionary changed size during iteration"). Every
# trace and lowering of this module holds this lock; `.compile()` (XLA, GIL released) runs outside.
TRACE_LOCK = threading.RLock()


def shard_trainer(trainer: Any, mesh: Mesh, hp_batched: bool = False) -> ShardedTrainer:
    """Shard `trainer` (oc_jax.core.train.make_train) over `mesh` (see `make_mesh`).

    `hp_batched=True` when every HParams leaf has the leading [B] axis too (one hyper-parameter
    setting per vmapped run, e.g. a sweep): it is then split over the seed axis like the keys.
    The jitted functions are traced under `jax.set_mesh(mesh)`, which turns on `shard_minibatches`.
    """
    hp_axis = 0 if hp_batched else None
    seed_sh = NamedSharding(mesh, P(SEED_AXIS))
    hp_sh = NamedSharding(mesh, P(SEED_AXIS) if hp_batched else P())
    replicated = NamedSharding(mesh, P())
    v_init = jax.vmap(trainer.init, in_axes=(0, hp_axis), spmd_axis_name=SEED_AXIS)
    v_chunk = jax.vmap(trainer.train_chunk, in_axes=(0, hp_axis), spmd_axis_name=SEED_AXIS)

    def shardings(state):
        return state_shardings(mesh, state, trainer.config.num_envs)

    def abstract(keys, hp):
        with TRACE_LOCK:
            shapes = jax.eval_shape(v_init, keys, hp)
        return jax.tree.map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s),
                            shapes, shardings(shapes))

    def place_hp(hp):
        return to_global(hp, jax.tree.map(lambda _: hp_sh, hp))

    def place_keys(keys):
        return to_global(keys, seed_sh)

    def place(state):
        return to_global(state, shardings(state))

    def compile_init(keys, hp):
        if mesh.devices.size > 1 and mesh.devices.flat[0].platform == "cpu":
            # XLA:CPU (jax 0.10) work-around: the sharded init (QR of orthogonal initialisers as
            # LAPACK calls, several host devices at once) parks every XLA thread on its first run
            # for 64-wide layers. Init on one device and place the result; the training chunk is
            # unaffected. Every process computes the same full state and keeps its shards.
            plain = jax.jit(jax.vmap(trainer.init, in_axes=(0, hp_axis)))
            return lambda k, h: place(jax.device_get(plain(fetch(k), fetch(h))))
        keys, hp = place_keys(keys), place_hp(hp)
        with TRACE_LOCK, jax.set_mesh(mesh):
            jitted = jax.jit(v_init, in_shardings=(seed_sh, hp_sh),
                             out_shardings=shardings(abstract(keys, hp)))
            lowered = jitted.lower(keys, hp)
        compiled = lowered.compile()
        return lambda k, h: compiled(place_keys(k), place_hp(h))

    def lower_chunk(state, hp):
        sh = shardings(state)
        hp_tree = jax.tree.map(lambda _: hp_sh, hp)
        jitted = jax.jit(v_chunk, in_shardings=(sh, hp_tree), out_shardings=(sh, replicated),
                         donate_argnums=0)
        with TRACE_LOCK, jax.set_mesh(mesh):
            return jitted.lower(state, place_hp(hp))

    def compile_chunk(state, hp):
        return lower_chunk(state, hp).compile()

    def init(keys, hp):
        return compile_init(keys, hp)(keys, hp)

    return ShardedTrainer(mesh, trainer, hp_batched, abstract, shardings, place, place_hp, place_keys,
                          compile_init, lower_chunk, compile_chunk, init)


def fetch(tree: Any) -> Any:
    """Device -> host numpy for replicated or fully addressable arrays (any process count)."""
    def get(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            if x.is_fully_replicated:
                return np.asarray(x.addressable_data(0))

            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree.map(get, tree)
