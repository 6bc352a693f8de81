"""Checkpoints of the whole training state with orbax (atomic: written to a temporary folder, then
renamed), plus the host loop's position, for bit-identical resume.

A checkpoint `RUN_DIR/checkpoints/<chunk>/` holds `agent` (what acting needs, the same for every
driver: each seed's parameters and observation normaliser statistics, `agent_part`), `state` (the
driver's whole state for resume: the device driver's vmapped `TrainState`, the host driver's
learner and its pool's replay record) and `meta` (the chunk index, env steps, how many metric rows
were written, and the static config it belongs to). `read_agent` reads the agent part alone, with
no restore target, so an agent loads with no env built and no program compiled. Missing, partial or
incompatible checkpoints raise `CheckpointError` with one line; nothing falls back to a fresh start.
Reads run inside `oc_jax.quiet.silenced`, so the checkpoint library's own logging of a failed read
stays off the terminal. `verify` reads the latest checkpoint whole without a restore target (no
compile needed): the pre-flight check of `--resume`.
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
    normaliser statistics as a nested dict}, each leaf with a leading seed axis [S, ...]. Saved
    by every driver beside its own state, read back by `read_agent` with no restore target."""
    return {"params": params, "norm": serialization.to_state_dict(norm)}


def save(run_dir: Path, chunk: int, state: Any, meta: dict[str, Any],
         agent: dict[str, Any] | None = None) -> None:
    """Write checkpoint `chunk` (host copies of the arrays; safe to donate `state` afterwards):
    `state` (the driver's whole state, for resume), `meta`, and `agent` (`agent_part`) when given.

    With several processes every process must call it (orbax coordinates the write)."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    host = jax.tree.map(_host_or_global, state)
    items = {}
    if agent is not None:
        items["agent"] = ocp.args.StandardSave(jax.tree.map(_host_or_global, agent))
    meta = {**meta, "num_leaves": len(jax.tree.leaves(host))}
    failure = None
    # the library's output of a failed write stays off the terminal: what it prints and what it
    # logs (absl's handler may hold a stream of its own, which `silenced` does not see)
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.CRITICAL + 1)
    record = jax.process_index() == 0
    with silenced(drop_all=True):
        try:
            if record:  # all in checkpoints/ is ours until the write is recorded file by file
                folders.record_open_folder(Path(run_dir) / CKPT_DIR)
            with _manager(run_dir, create=True) as mngr:
                mngr.save(chunk, args=ocp.args.Composite(state=ocp.args.StandardSave(_leaves(host)),
                                                         meta=ocp.args.JsonSave(meta), **items))
                mngr.wait_until_finished()
            if record:
                folders.record_tree(Path(run_dir) / CKPT_DIR / str(chunk))
                folders.record_open_folder(Path(run_dir) / CKPT_DIR, closed=True)
        except Exception as e:  # noqa: BLE001 - turned into one OSError line below
            failure = e
            _settle()
        finally:
            absl.setLevel(level)
    if failure is not None:
        raise _write_error(failure, Path(run_dir) / CKPT_DIR, chunk) from None


def _settle() -> None:
    """After a failed write: the writes still pending end in the library's threads a moment later,
    each logging or printing a traceback ("Event loop is closed", "_SignalingThread.run() raised"):
    wait, still silenced, until its threads are gone (at most WRITE_SETTLE_S) and a moment more."""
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


def verify(run_dir: Path) -> dict[str, Any]:
    """Read the latest checkpoint of `run_dir` whole (arrays as numpy, no restore target) -> its meta.

    CheckpointError (one line) if there is none or it cannot be read: partial, corrupt, or its
    number of arrays disagrees with its meta. Costs one read of the checkpoint, no compile."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    step = latest_or_raise(run_dir)
    try:
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(),
                                                             meta=ocp.args.JsonRestore()))
        meta, state = out["meta"], out["state"]
        if not isinstance(meta, dict) or not isinstance(state, dict):
            raise ValueError("no state/meta items")
        if len(state) > int(meta.get("num_leaves", len(state))):
            raise ValueError(f"{len(state)} arrays but meta names {meta.get('num_leaves')}")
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


def restore(run_dir: Path, abstract_state: Any) -> tuple[Any, dict[str, Any]]:
    """Restore the latest checkpoint into the structure/dtypes of `abstract_state`.

    Leaves given as `jax.ShapeDtypeStruct(..., sharding=s)` are restored as jax.Arrays placed on `s`
    (a checkpoint does not depend on the device layout that wrote it); others come back as numpy."""
    import orbax.checkpoint as ocp  # start-up: orbax loads at the first checkpoint

    step = latest_or_raise(run_dir)
    leaves, treedef = jax.tree.flatten(abstract_state)
    target = {k: jax.ShapeDtypeStruct(v.shape, v.dtype, sharding=getattr(v, "sharding", None))
              for k, v in _leaves(abstract_state).items()}
    try:
        with silenced(drop_all=True), _manager(run_dir, create=False) as mngr:
            out = mngr.restore(step, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()))
        if out["meta"].get("num_leaves") != len(leaves):
            raise ValueError("the training state has a different structure")
        restored = [out["state"][str(i)] if str(i) in target else np.zeros(x.shape, x.dtype)
                    for i, x in enumerate(leaves)]
        for i, (r, x) in enumerate(zip(restored, leaves)):
            if r.shape != x.shape or r.dtype != x.dtype:
                raise ValueError(f"leaf {i} is {r.dtype}{list(r.shape)}, expected {x.dtype}{list(x.shape)}")
    except Exception as e:  # orbax raises many types for partial/corrupt/mismatched trees
        raise CheckpointError(f"checkpoint {step} in '{run_dir}' cannot be restored "
                              f"(partial, corrupt or from a different config): {_first_line(e)}") from None
    return jax.tree.unflatten(treedef, restored), out["meta"]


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
    """The latest checkpoint's state as {leaf index: numpy array} (zero-size leaves absent) and its
    meta, without a restore target: what a checkpoint without an agent part is read from."""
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
    where = f"checkpoint {meta.get('chunk', meta.get('iteration', meta.get('step', '?')))} in '{run_dir}'"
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
