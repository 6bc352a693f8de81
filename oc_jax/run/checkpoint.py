"""Checkpoints with orbax (atomic: written to a temporary folder, then renamed): one schema for every
driver, for bit-identical resume, and the readers of the checkpoints older versions wrote.

A checkpoint `RUN_DIR/checkpoints/<step>/` (`step`: the loop steps done, `loop.Driver`: chunks on
the device, updates on the host) holds three items and `meta`, the same for every driver:

* `agent` -- what acting needs (`agent_part`): {"params": the networks' parameters, "norm": the
  observation normaliser statistics as a nested dict}. Stored as a tree, so it is read back with no
  restore target (`read_agent`): an agent loads with no env built and no program compiled.
* `learner` -- the rest of the training state every driver has (`learner_part`): {"opt_state": the
  per-option optimiser states, "rng": the key, "iteration" and "env_steps": the counters, "obs",
  "option", "option_steps": each env's normalised observation, running option and how long it has
  run}.
* `extras` -- what only its driver has: the device driver's env states {"env_state": [S, N, ...]},
  the host driver's replay record of its env pool {"pool": `HostVecEnv.snapshot`'s arrays}.
* `meta` -- {"format": FORMAT, "driver": "device" | "host", "step", "env_steps", "metric_rows",
  "config" (the static config it belongs to), "items": {item: its number of arrays}} and the
  driver's own fields (the host's "pool": the snapshot's sizes; a sweep group's "cells" and
  "train_seconds", its "metric_rows" one count per cell).

Every leaf has a leading seed axis [S, ...] (the host driver's S is 1). `train_items(state, extras)`
splits a `TrainState` into the items, `train_state(target, items, env_state)` joins them again.
`learner` and `extras` are stored array by array in the order of their tree (orbax refuses
zero-size arrays, which MJX data has; those are rebuilt from the restore target). `save` and
`restore` write and read any items by name (a test's stand-in state too).

Checkpoints written before this schema (no "format" in meta; `is_legacy`) hold one `state` item, the
driver's whole state array by array (the device driver's vmapped `TrainState`; the host driver's
{"env", "learner"}), and, once the agent part existed, an `agent` item. They still load and
evaluate (`read_agent`; `read_leaves` where the agent part is missing) and resume
(`restore_legacy`).

Missing, partial or incompatible checkpoints raise `CheckpointError` with one line; nothing falls
back to a fresh start. Reads run inside `oc_jax.quiet.silenced`, so the checkpoint library's own
logging of a failed read stays off the terminal. `verify` reads the latest checkpoint whole without
a restore target (no compile needed): the pre-flight check of `--resume`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from oc_jax.core.config import ConfigError, from_dict, to_dict
from oc_jax.quiet import silenced
from oc_jax.run import folders
from oc_jax.run.metrics import METRICS_FILE

CKPT_DIR = "checkpoints"
WRITE_SETTLE_S = 30.0  # at most, after a failed checkpoint write (`_settle`)
FORMAT = 2  # meta["format"] of the schema above; older checkpoints have none (`is_legacy`)
AGENT, LEARNER, EXTRAS = "agent", "learner", "extras"
TREES = (AGENT,)  # items stored as trees (read with no target); the others array by array
LEGACY_STATE = "state"  # the one state item of a checkpoint before FORMAT


class CheckpointError(ValueError):
    pass


@contextlib.contextmanager
def _manager(run_dir: Path, create: bool):
    """orbax's manager of `run_dir`/checkpoints, handed the folder as `folders.library_path` names
    it (a descriptor's /proc name: orbax globs `[ ]` and splits at `\\` in a plain path, and
    recreated a renamed folder's old path). Several processes share one plain absolute path."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    options = ocp.CheckpointManagerOptions(max_to_keep=2, create=create,
                                           enable_async_checkpointing=False)
    if jax.process_count() > 1:
        with ocp.CheckpointManager((Path(run_dir) / CKPT_DIR).absolute(), options=options) as m:
            yield m
        return
    with folders.library_path(run_dir) as base, \
            ocp.CheckpointManager(base / CKPT_DIR, options=options) as m:
        yield m


def _leaves(tree: Any) -> dict[str, Any]:
    """The non-empty leaves as {"<index>": leaf}. orbax refuses zero-size arrays (MJX data has
    some, e.g. `act` for models without activations); those are rebuilt from the target on restore."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if x.size > 0}


def _host_or_global(x: Any) -> Any:
    """Host copy of an array this process holds whole; arrays spread over several processes stay
    global jax.Arrays, which orbax writes collectively (each process its own shards)."""
    return x if isinstance(x, jax.Array) and not x.is_fully_addressable else np.asarray(x)


def agent_part(params: Any, norm: Any) -> dict[str, Any]:
    """The agent part of a checkpoint: {"params": the networks' parameters, "norm": the observation
    normaliser statistics as a nested dict}, each leaf with a leading seed axis [S, ...]. Read back
    by `read_agent` with no restore target."""
    return {"params": params, "norm": serialization.to_state_dict(norm)}


def learner_part(state: Any) -> dict[str, Any]:
    """The learner part of a `TrainState` (or of its abstract shapes): optimiser states, key,
    counters and each env's option state (see the module docstring)."""
    a = state.actor
    return {"opt_state": state.opt_state, "rng": state.rng, "iteration": state.iteration,
            "env_steps": state.env_steps, "obs": a.obs, "option": a.option,
            "option_steps": a.option_steps}


def train_items(state: Any, extras: dict[str, Any]) -> dict[str, Any]:
    """The items of a checkpoint of `state` (a `TrainState` with leaves [S, ...], or its abstract
    shapes: the restore targets) and the driver's `extras`."""
    return {AGENT: agent_part(state.params, state.actor.norm), LEARNER: learner_part(state),
            EXTRAS: extras}


def train_state(target: Any, items: dict[str, Any], env_state: Any) -> Any:
    """The `TrainState` of restored `items`, in the structure of `target` (the abstract state they
    were restored into), its envs' state `env_state` (the device driver keeps it in its extras; the
    host driver rebuilds it by replaying its pool)."""
    agent, lr = items[AGENT], items[LEARNER]
    actor = target.actor.replace(env_state=env_state, obs=lr["obs"], option=lr["option"],
                                 option_steps=lr["option_steps"],
                                 norm=serialization.from_state_dict(target.actor.norm, agent["norm"]))
    return target.replace(params=agent["params"], opt_state=lr["opt_state"], actor=actor,
                          rng=lr["rng"], env_steps=lr["env_steps"], iteration=lr["iteration"])


def is_legacy(meta: dict[str, Any]) -> bool:
    """A checkpoint written before the schema (one `state` item; see the module docstring)."""
    return "format" not in meta


def driver_of(meta: dict[str, Any]) -> str:
    """Which driver wrote a checkpoint: "device" or "host" (a legacy host checkpoint's meta names
    its update and its env pool)."""
    if not is_legacy(meta):
        return str(meta.get("driver", "device"))
    return "host" if "iteration" in meta and "env" in meta else "device"


def check_driver(meta: dict[str, Any], driver: str, run_dir: Path) -> None:
    """A checkpoint was written by `driver` ("device" or "host"): else CheckpointError."""
    if driver_of(meta) != driver:
        raise CheckpointError(f"checkpoint in '{run_dir}' is not a {driver}-env checkpoint")


def _stored(name: str, tree: Any) -> Any:
    """Item `name` as orbax stores it: a tree (`TREES`) or its non-empty arrays (`_leaves`)."""
    return tree if name in TREES else _leaves(tree)


def save(run_dir: Path, step: int, items: dict[str, Any], meta: dict[str, Any]) -> None:
    """Write checkpoint `step` (host copies of the arrays; safe to donate the state afterwards):
    each of `items` ({name: tree}: `train_items` for a driver) and `meta` (with "format" and each
    item's number of arrays added).

    With several processes every process must call it (orbax coordinates the write)."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    host = {k: jax.tree.map(_host_or_global, v) for k, v in items.items()}
    meta = {**meta, "format": FORMAT, "items": {k: len(jax.tree.leaves(v)) for k, v in host.items()}}
    args = {k: ocp.args.StandardSave(_stored(k, v)) for k, v in host.items()}
    failure = None
    record = jax.process_index() == 0
    if record:  # all in checkpoints/ is ours until the write is recorded file by file
        folders.record_open_folder(Path(run_dir) / CKPT_DIR)
    # the library's output of a failed write stays off the terminal: what it prints and what it
    # logs (absl's handler may hold a stream of its own, which `silenced` does not see)
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.CRITICAL + 1)
    with silenced(drop_all=True):
        try:
            with _manager(run_dir, create=True) as mngr:
                mngr.save(step, args=ocp.args.Composite(meta=ocp.args.JsonSave(meta), **args))
                mngr.wait_until_finished()
        except Exception as e:  # noqa: BLE001 - turned into one OSError line below
            failure = e
            _settle()
        finally:
            absl.setLevel(level)
    if failure is not None:
        raise _write_error(failure, Path(run_dir) / CKPT_DIR, step) from None
    if record:  # the checkpoint is whole; a failure here names the manifest, not the checkpoint
        folders.record_tree(Path(run_dir) / CKPT_DIR / str(step))
        folders.record_open_folder(Path(run_dir) / CKPT_DIR, closed=True)


class _LeftoverWrites(logging.Filter):
    """asyncio's report of a failed write of the checkpoint library that nobody awaited any more
    ("Task exception was never retrieved" and a traceback through orbax or tensorstore), logged
    whenever the task is collected, at the interpreter's exit too: the failure was the write's own,
    already raised by `save` as one line. Every other record passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        first = str(record.msg).split("\n", 1)[0]
        if not first.endswith(" exception was never retrieved") or not record.exc_info:
            return True
        frames = traceback.extract_tb(record.exc_info[2])
        return not any(f"{os.sep}{lib}{os.sep}" in f.filename for f in frames
                       for lib in ("orbax", "tensorstore"))


def _settle() -> None:
    """After a failed write: the writes still pending end in the library's threads a moment later,
    each logging or printing a traceback ("Event loop is closed", "_SignalingThread.run() raised"):
    wait, still silenced, until its threads are gone (at most WRITE_SETTLE_S) and a moment more.
    The tasks of those writes report their errors when they are collected, which may be after that
    (at exit): asyncio's logger drops those reports from then on (`_LeftoverWrites`)."""
    asyncio_log = logging.getLogger("asyncio")
    if not any(isinstance(f, _LeftoverWrites) for f in asyncio_log.filters):
        asyncio_log.addFilter(_LeftoverWrites())
    deadline = time.monotonic() + WRITE_SETTLE_S
    while time.monotonic() < deadline and any(
            type(t).__module__.startswith("orbax.") for t in threading.enumerate()
            if t is not threading.current_thread()):
        time.sleep(0.05)
    time.sleep(min(1.0, max(0.0, deadline - time.monotonic())))


def _write_error(e: Exception, ckpt_dir: Path, chunk: int) -> Exception:
    """A failed checkpoint write -> an OSError naming the checkpoint (disk full, file too large,
    permission: the checkpoint library reports the OS error inside a ValueError), its temporary
    folder removed; anything else unchanged. The previous checkpoint is untouched (atomic writes)."""
    for tmp in ckpt_dir.glob(f"{chunk}.orbax-checkpoint-tmp*"):
        shutil.rmtree(tmp, ignore_errors=True)
    m = re.search(r"os_error_code='?(\d+)", str(e))
    if isinstance(e, OSError) and e.errno:
        code = e.errno
    elif m is not None:
        code = int(m.group(1))
    else:
        return e
    return OSError(code, f"checkpoint {chunk} cannot be written ({os.strerror(code)})",
                   str(ckpt_dir / str(chunk)))


def latest(run_dir: Path) -> int | None:
    if not (Path(run_dir) / CKPT_DIR).is_dir():
        return None
    try:
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            return mngr.latest_step()
    except Exception as e:  # noqa: BLE001 - e.g. an unreadable checkpoints folder
        raise CheckpointError(f"checkpoints of '{run_dir}' cannot be listed: {_first_line(e)}") from None


def _first_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return msg[:200]


def latest_or_raise(run_dir: Path) -> int:
    """The latest checkpoint step of `run_dir`; CheckpointError (one line) if it has none."""
    step = latest(run_dir)
    if step is None:
        raise CheckpointError(f"run folder '{run_dir}' has no checkpoint to resume from "
                              f"(expected {Path(run_dir) / CKPT_DIR}/<chunk>/)")
    return step


def _counts(meta: dict[str, Any]) -> dict[str, int | None]:
    """{item: its number of arrays} of a checkpoint's meta (a legacy one: its one state item, of a
    count its meta may not name)."""
    if is_legacy(meta):
        n = meta.get("num_leaves")
        return {LEGACY_STATE: None if n is None else int(n)}
    return {k: int(v) for k, v in meta.get("items", {}).items()}


def verify(run_dir: Path) -> dict[str, Any]:
    """Read the latest checkpoint of `run_dir` whole (arrays as numpy, no restore target) -> its meta.

    CheckpointError (one line) if there is none or it cannot be read: partial, corrupt, or its
    number of arrays disagrees with its meta. Costs one read of the checkpoint, no compile."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    meta = read_meta(run_dir)
    step = latest_or_raise(run_dir)
    try:
        if not isinstance(meta, dict):
            raise ValueError("no meta item")
        counts = _counts(meta)
        if not counts:
            raise ValueError("its meta names no items")
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            out = mngr.restore(step, args=ocp.args.Composite(
                **{k: ocp.args.StandardRestore() for k in counts}))
        for k, want in counts.items():
            if not isinstance(out[k], dict):
                raise ValueError(f"no '{k}' item")
            got = len(jax.tree.leaves(out[k]))
            if want is not None and (got > want or (k in TREES and got != want)):
                raise ValueError(f"{got} arrays in '{k}' but meta names {want}")
    except Exception as e:  # noqa: BLE001 - orbax raises many types for partial/corrupt trees
        raise CheckpointError(f"checkpoint {step} in '{run_dir}' cannot be read (partial or corrupt): "
                              f"{_first_line(e)}") from None
    return meta


def read_meta(run_dir: Path) -> dict[str, Any]:
    """The `meta` of the latest checkpoint (to build the restore target of variable-size states)."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    step = latest_or_raise(run_dir)
    try:
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint {step} in '{run_dir}' cannot be read (partial or corrupt): "
                              f"{_first_line(e)}") from None


def _target(x: Any) -> jax.ShapeDtypeStruct:
    return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None))


def _restore_items(run_dir: Path, targets: dict[str, Any],
                   legacy: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """The latest checkpoint's items named in `targets`, each into its target's structure and
    dtypes, and its meta. A legacy checkpoint only through `restore_legacy`, a new one only not."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    step = latest_or_raise(run_dir)
    meta = read_meta(run_dir)
    try:
        if is_legacy(meta) != legacy:
            raise ValueError("written by an older version: it is read by `restore_legacy`" if not legacy
                             else "written in the current format: it is read by `restore`")
        counts = _counts(meta)
        args = {k: ocp.args.StandardRestore(jax.tree.map(_target, v) if k in TREES else
                                            {i: _target(x) for i, x in _leaves(v).items()})
                for k, v in targets.items()}
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            out = mngr.restore(step, args=ocp.args.Composite(**args))
        restored = {}
        for k, tree in targets.items():
            leaves, treedef = jax.tree.flatten(tree)
            if counts.get(k) != len(leaves):
                raise ValueError(f"its '{k}' has a different structure")
            got = jax.tree.leaves(out[k]) if k in TREES else [
                out[k][str(i)] if str(i) in out[k] else np.zeros(x.shape, x.dtype)
                for i, x in enumerate(leaves)]
            for i, (r, x) in enumerate(zip(got, leaves)):
                if r.shape != x.shape or r.dtype != x.dtype:
                    raise ValueError(f"'{k}' leaf {i} is {r.dtype}{list(r.shape)}, expected "
                                     f"{x.dtype}{list(x.shape)}")
            restored[k] = jax.tree.unflatten(treedef, got)
    except Exception as e:  # orbax raises many types for partial/corrupt/mismatched trees
        raise CheckpointError(f"checkpoint {step} in '{run_dir}' cannot be restored "
                              f"(partial, corrupt or from a different config): {_first_line(e)}") from None
    return restored, meta


def restore(run_dir: Path, targets: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Restore the items named in `targets` ({name: abstract tree}: `train_items` of the abstract
    state for a driver) of the latest checkpoint into their structures and dtypes -> (items, meta).

    Leaves given as `jax.ShapeDtypeStruct(..., sharding=s)` are restored as jax.Arrays placed on `s`
    (a checkpoint does not depend on the device layout that wrote it); others come back as numpy."""
    return _restore_items(run_dir, targets, legacy=False)


def restore_legacy(run_dir: Path, abstract_state: Any) -> tuple[Any, dict[str, Any]]:
    """The legacy reader: the one state item of a checkpoint written before the schema (`is_legacy`)
    restored into the structure of `abstract_state` (the driver's whole state as it was then) ->
    (state, meta); leaves placed as `restore` places them."""
    items, meta = _restore_items(run_dir, {LEGACY_STATE: abstract_state}, legacy=True)
    return items[LEGACY_STATE], meta


def read_agent(run_dir: Path) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """The agent part (`agent_part`, numpy leaves [S, ...]) and meta of the latest checkpoint, read
    without a restore target (no env, no program); None for a checkpoint written before the agent
    part existed (`read_leaves` then)."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    step = latest_or_raise(run_dir)
    meta = read_meta(run_dir)
    if not (Path(run_dir) / CKPT_DIR / str(step) / "agent").is_dir():
        return None, meta
    try:
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            out = mngr.restore(step, args=ocp.args.Composite(agent=ocp.args.StandardRestore()))
    except Exception as e:  # noqa: BLE001  (orbax raises many types for partial/corrupt trees)
        raise CheckpointError(f"checkpoint {step} in '{run_dir}' cannot be read: "
                              f"{_first_line(e)}") from None
    return jax.tree.map(np.asarray, out["agent"]), meta


def read_leaves(run_dir: Path) -> tuple[dict[int, np.ndarray], dict[str, Any]]:
    """The legacy reader of an agent: a legacy checkpoint's state as {leaf index: numpy array}
    (zero-size leaves absent) and its meta, without a restore target: what a checkpoint without an
    agent part is read from."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    step = latest_or_raise(run_dir)
    try:
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(),
                                                             meta=ocp.args.JsonRestore()))
    except Exception as e:  # noqa: BLE001  (orbax raises many types for partial/corrupt trees)
        raise CheckpointError(f"checkpoint {step} in '{run_dir}' cannot be read: "
                              f"{_first_line(e)}") from None
    return {int(k): np.asarray(v) for k, v in out["state"].items()}, out["meta"]


def check_config(meta: dict[str, Any], config: Any, run_dir: Path) -> None:
    """A checkpoint belongs to `config` (the run folder's config.yaml): else CheckpointError naming
    the first differing field. Fields added to `Config` after the checkpoint was written count as
    their defaults, so runs stay resumable across versions that only add settings."""
    saved = meta.get("config")
    try:
        same = saved is not None and from_dict(saved) == config
    except ConfigError as e:
        raise CheckpointError(f"checkpoint in '{run_dir}' has a config this version cannot read ({e})") \
            from None
    if not same:
        now, old = to_dict(config), to_dict(from_dict(saved or {}))
        k = next((k for k in now if now[k] != old.get(k)), "?")
        raise CheckpointError(
            f"checkpoint in '{run_dir}' was written with a different config than its config.yaml "
            f"(field '{k}': {old.get(k)!r} in the checkpoint, {now.get(k)!r} in config.yaml)")


def check_metrics(run_dir: Path, meta: dict[str, Any], seeds: list[int]) -> None:
    """metrics.jsonl of `run_dir` agrees with the checkpoint `meta` before a resume: it holds at
    least the `metric_rows` rows the checkpoint was written after (complete JSON lines), of the
    run's `seeds`, none past the checkpoint's env steps. Else CheckpointError saying what is
    missing (a resume would otherwise leave a silent gap in the curve)."""
    want = int(meta.get("metric_rows", 0))
    path = Path(run_dir) / METRICS_FILE
    where = f"checkpoint {meta.get('step', meta.get('chunk', meta.get('iteration', '?')))} in '{run_dir}'"
    try:
        lines = path.read_text().splitlines()[:want] if want else []
    except FileNotFoundError:
        lines = []
    except (OSError, UnicodeDecodeError) as e:
        raise CheckpointError(f"'{path}': cannot be read ({getattr(e, 'strerror', None) or e})") from None
    rows = []
    for i, line in enumerate(lines):
        try:
            r = json.loads(line)
            rows.append((int(r["seed"]), int(r["env_steps"])))
        except (ValueError, KeyError, TypeError):
            raise CheckpointError(f"'{path}' line {i + 1} is not a metrics row (corrupt); {where} "
                                  f"needs its first {want} rows intact") from None
    if len(rows) < want:
        raise CheckpointError(f"'{path}' holds {len(rows)} rows but {where} was written after {want}: "
                              f"{want - len(rows)} rows are missing, so resuming would leave a gap in "
                              "the curve; put the lost rows back or start the run again")
    last: dict[int, tuple[int, int]] = {}  # seed -> (its last env step, line)
    for i, (s, t) in enumerate(rows):
        if s in last and t <= last[s][0]:
            raise CheckpointError(
                f"'{path}' line {i + 1}: seed {s} at env step {t} after line {last[s][1] + 1} at env "
                f"step {last[s][0]}: a row was duplicated, reordered or lost, so resuming would leave "
                "a gap in the curve; put the lost rows back or start the run again")
        last[s] = (t, i)
    stray = sorted({s for s, _ in rows} - set(seeds))
    if stray:
        raise CheckpointError(f"'{path}' has rows of seed(s) {stray} that the run (seeds {seeds}) does "
                              "not have: it belongs to another run")
    steps = meta.get("env_steps")
    if steps is not None and rows and max(t for _, t in rows) > int(steps):
        raise CheckpointError(f"'{path}' has rows past env step {steps}, where {where} stands: it does "
                              "not belong to this checkpoint")
