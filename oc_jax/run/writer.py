"""What a training run writes into its run folder, besides its checkpoints: `RunWriter`.

One `RunWriter` owns, for one run folder and one process, every file the run appends to or
writes as it goes: metrics.jsonl (process 0: one row per seed and update, appended per loop step;
on resume first checked against the checkpoint, `checkpoint.check_metrics`, then cut back to the
rows the checkpoint was written after, so none is duplicated), the optional TensorBoard event
files (`tb/`, process 0, `config.tensorboard`), this process's log (`logs/process_<i>.log`,
timestamped lines, appended on resume), the folder-identity guard (the folder is still the one
the run started writing: same inode, same marker, writable; else one `RunDirError` line), and
summary.json (atomic, at the end). Every file goes through oc_jax/run/folders.py and keeps its
record in the folder's manifest: the appended files are marked after each checkpoint (`mark`) and
closed as finished, or as still open when the run stops resumable (`close`). The loop
(oc_jax/run/loop.py) hands it each loop step's metrics; checkpoints are the driver's.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from oc_jax.boundary import no_space
from oc_jax.run import checkpoint
from oc_jax.run.folders import (
    RunDirError,
    TrackedFile,
    identity,
    make_folder,
    read_marker,
    record_open_folder,
    record_tree,
    write_text,
)
from oc_jax.run.metrics import METRICS_FILE, metric_rows, read_metrics

SUMMARY_FILE = "summary.json"
TB_DIR = "tb"


class _ProcessLog:
    """`RUN_DIR/logs/process_<i>.log`: this process's own timestamped lines (appended on resume)."""

    def __init__(self, out: Path):
        path = out / "logs" / f"process_{jax.process_index()}.log"
        make_folder(path.parent, out)
        self._f = TrackedFile(path)

    def write(self, line: str) -> None:
        self._f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {line}\n")
        self._f.flush()

    def mark(self) -> None:
        self._f.mark()

    def close(self) -> None:
        self._f.close()


class _NullFile:
    """metrics.jsonl of a process other than 0: rows go nowhere."""

    def write(self, text: str) -> None: ...
    def flush(self) -> None: ...
    def mark(self) -> None: ...
    def close(self, final: bool = True) -> None: ...


class RunWriter:
    """The files of run folder `out` written while it trains (see the module docstring).

    `seeds` names the rows' elements, `unit` what a loop step is called in the lines ("chunk",
    "update"). `main`: this is process 0 (metrics, TensorBoard, the guard and the summary are its
    alone). On `resume`, `meta` is the restored checkpoint's (its `metric_rows` are kept).
    `on_lost()` runs when the guard finds the folder gone (the claim then has nothing left to roll
    back). Opening it creates `logs/` and opens the files; an unwritable folder is one
    `RunDirError` line."""

    def __init__(self, out: Path, seeds: list[int], *, unit: str = "chunk", main: bool = True,
                 resume: bool = False, meta: dict[str, Any] | None = None,
                 tensorboard: bool = False, on_lost: Callable[[], None] | None = None):
        self.out, self.seeds, self.unit, self.main = Path(out), list(seeds), unit, main
        self._on_lost = on_lost
        self.rows = int(meta["metric_rows"]) if resume and meta is not None else 0
        if resume and main:  # rows, seeds and steps agree with the checkpoint (else one line)
            checkpoint.check_metrics(self.out, meta or {}, self.seeds)
        self._identity, self._marker = identity(self.out), read_marker(self.out)
        try:
            self._log = _ProcessLog(self.out)
        except OSError as e:
            if no_space(e) is not None:  # the loop says what is kept
                raise
            raise RunDirError(f"run folder '{out}': cannot be written ({e.strerror})") from None
        self._tb = None
        self._metrics: TrackedFile | _NullFile = _NullFile()
        try:
            if tensorboard and main:
                from tensorboardX import SummaryWriter  # optional: tensorboardX, only when asked for

                record_open_folder(self.out / TB_DIR, root=self.out)  # recorded when it closes
                self._tb = SummaryWriter(str(self.out / TB_DIR))
            if main:
                path = self.out / METRICS_FILE
                if resume:  # drop the rows written after the checkpoint, so none is duplicated
                    kept = path.read_text().splitlines(keepends=True)[:self.rows] \
                        if path.exists() else []
                    write_text(path, "".join(kept))
                self._metrics = TrackedFile(path)
        except BaseException:
            self.close(final=False)
            raise

    # --- as the run goes -------------------------------------------------------------------------
    def log(self, line: str) -> None:
        """A timestamped line in this process's log."""
        self._log.write(line)

    def check(self, done: int) -> None:
        """The run folder is still the one this run writes (same inode, same marker: an `rm -rf`
        that lost a race with a write leaves the folder but not its marker, and writable): else one
        `RunDirError` line (after `on_lost()`). Only process 0 checks."""
        if self.main and (identity(self.out) != self._identity
                          or read_marker(self.out) != self._marker
                          or not os.access(self.out, os.W_OK | os.X_OK)):
            if self._on_lost is not None:
                self._on_lost()
            raise RunDirError(f"run folder '{self.out}' was deleted, replaced or made unwritable "
                              f"during the run; stopped after {self.unit} {done} (nothing more "
                              "written)")

    def append(self, done: int, metrics: dict[str, np.ndarray], env_step: int) -> None:
        """Loop step `done`'s metrics ({name: [B, iters]}) as rows of metrics.jsonl and TensorBoard
        scalars (after `check`), and a line in the log naming `env_step` (per seed)."""
        self.check(done)
        rows = metric_rows(metrics, self.seeds)
        try:
            for r in rows:
                self._metrics.write(json.dumps(r) + "\n")
            self._metrics.flush()
        except OSError as e:
            if no_space(e) is not None:  # the loop says what is kept
                raise
            raise RunDirError(f"run folder '{self.out}': cannot be written ({e.strerror}); stopped "
                              f"after {self.unit} {done - 1}") from None
        self.rows += len(rows)
        self.log(f"{self.unit} {done}: env step {env_step} per seed")
        if self._tb is not None:
            for r in rows:
                for k, v in r.items():
                    if isinstance(v, (int, float)) and k not in ("seed", "env_steps"):
                        self._tb.add_scalar(f"seed{r['seed']}/{k}", v, r["env_steps"])

    def mark(self) -> None:
        """After a checkpoint: the manifest records what the appended files hold now."""
        self._log.mark()
        self._metrics.mark()

    def close(self, final: bool = True, last_line: str | None = None) -> None:
        """Close every file: metrics.jsonl recorded as finished (`final`), or as open (a resume
        appends to it: an interrupted run, or an error); then `last_line` logged; TensorBoard's
        files recorded; the log closed. Idempotent."""
        try:
            self._metrics.close(final=final)
            if last_line is not None:
                self.log(last_line)
        finally:
            self._close_rest()

    def _close_rest(self) -> None:
        if self._tb is not None:
            self._tb.close()
            with contextlib.suppress(OSError):
                record_tree(self.out / TB_DIR, root=self.out)
                record_open_folder(self.out / TB_DIR, root=self.out, closed=True)
            self._tb = None
        self._log.close()

    # --- at the end ------------------------------------------------------------------------------
    def read_rows(self) -> list[dict[str, Any]]:
        """The rows of metrics.jsonl, as written."""
        return read_metrics(self.out)

    def write_summary(self, summary: dict[str, Any]) -> None:
        """summary.json (atomic), every field of `summary` but "out_dir"."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            write_text(self.out / SUMMARY_FILE, json.dumps(
                {k: v for k, v in summary.items() if k != "out_dir"}, indent=2))
