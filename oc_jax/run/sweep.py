"""Running a sweep: its groups' programs compiled (ahead, in threads, on a GPU) and trained, cell by cell.

The grid and its groups are oc_jax/run/sweep_spec.py; the folder, its cells and their status
oc_jax/run/sweep_folder.py; cells.csv and curves.png oc_jax/report/sweeps.py (the shell passes
`on_cell_done` and draws the figure). A group of cells runs as ONE compiled program: their keys and
hyper-parameters are stacked and `jax.vmap`ped (B = settings x seeds): a `drivers.DeviceDriver` run
through the same chunk loop as `oc-jax train` (`loop.drive`). Seed s gets the key it gets in
`oc-jax train --set seed=s`, so a cell can be rerun alone. In a packed group (cells that differ only
in `num_options`) the program is `max_options` wide and each cell's option count is traced; a
cell's metrics.jsonl is cut back to its own option count, so it has the fields of a plain run.

A cell whose losses or parameters go non-finite is marked failed and stops logging; the others
in its program finish. A group checkpoints its whole vmapped state every `checkpoint_every` chunks
and at a signal (SWEEP_DIR/groups/<id>/, oc_jax/run/sweep_folder.py); `resume` skips cells that
have a summary (done or failed), continues a cut-off group from its latest checkpoint (its cells'
rows cut back to what the checkpoint covers: the rows are those of an uninterrupted sweep), and
runs the other pending cells from the start.
Host-stepped envs (gym:, pyflyt:) cannot be vmapped; their cells run one after another as
`oc-jax train` runs (`runner.run`), and a cut-off host cell resumes from its own checkpoint.

Signals, markers and locks as for runs (oc_jax/run/loop.py, oc_jax/run/folders.py): SIGINT/SIGTERM
only set a flag, acted on between programs, at chunk boundaries and at once during a compile. The
sweep folder is marked and locked (one writer); a replaced sweep folder is kept aside until the
first cell of the new sweep has finished; a sweep stopped or failed before that is rolled back (no
folder, or the old one renamed back).
"""

from __future__ import annotations

import concurrent.futures as futures
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.boundary import no_space
from oc_jax.core.analysis import cut_options
from oc_jax.core.config import to_dict
from oc_jax.core.train import seed_keys
from oc_jax.envs.registry import is_host_env
from oc_jax.quiet import configure_runtime
from oc_jax.run import checkpoint, provenance
from oc_jax.run.drivers import DeviceDriver
from oc_jax.run.folders import (
    Claim,
    TrackedFile,
    claim_folder,
    clear_folder,
    lock_existing,
    out_of_space,
    write_text,
)
from oc_jax.run.loop import Finished, Interrupted, NumericalError, drive, nonfinite_seeds, wait_for
from oc_jax.run.metrics import final_returns, metric_rows, read_metrics
from oc_jax.run.runner import run
from oc_jax.run.signals import StopSignal
from oc_jax.run.sweep_folder import (
    cell_dir,
    cell_status,
    check_rerun,
    cut_groups,
    group_dir,
    read_spec,
    remove_group,
    start_cell,
    start_group,
    write_spec,
    write_summary,
)
from oc_jax.run.sweep_spec import (
    Cell,
    SweepError,
    SweepSpec,
    cells,
    groups,
    program_config,
    select,
)

CellDone = Callable[[Path, SweepSpec], Any]  # (sweep folder, spec): after each finished cell


def _batch(cs: list[Cell]):
    keys = jnp.concatenate([seed_keys(c.seed, 1) for c in cs])
    hp = jax.tree.map(lambda *xs: jnp.stack(xs), *[c.config.hparams() for c in cs])
    return keys, hp


def _driver(cs: list[Cell]):
    """One group's device driver: the cells' keys and hyper-parameters stacked (B = len(cs))."""
    keys, hp = _batch(cs)  # hp.num_options: each cell's own option count
    driver = DeviceDriver(program_config(cs), keys, hp, hp_batched=True, seeds=list(range(len(cs))))
    ks = sorted({c.config.num_options for c in cs})
    driver.desc = f"{cs[0].config.env} {'/'.join(map(str, ks))}opt x{len(cs)}"
    return driver


def _truncate_rows(d: Path, n: int) -> None:
    """Keep the first `n` rows of cell `d`'s metrics.jsonl (those its group's checkpoint covers)."""
    p = d / "metrics.jsonl"
    kept = p.read_text().splitlines(keepends=True)[:n] if p.is_file() else []
    if len(kept) != n:
        raise checkpoint.CheckpointError(
            f"cell '{d}': metrics.jsonl has {len(kept)} rows, its group's checkpoint covers {n}; "
            "the cell cannot resume (rerun the sweep into a new folder)")
    write_text(p, "".join(kept))


def _run_group(sweep_dir: Path, cs: list[Cell], driver, progress: bool, stop: StopSignal,
               resume: bool = False, on_checkpoint: Callable[[], Any] = lambda: None) -> int | None:
    """Train one group (one program, cells vmapped); returns the signal number if interrupted.

    The group checkpoints its whole vmapped state into its group folder (`sweep_folder.group_dir`)
    every `checkpoint_every` chunks and at a signal; `resume` continues from the latest of those,
    each cell's metrics.jsonl cut back to the rows the checkpoint covers, so a resumed group writes
    the rows an uninterrupted one would. `on_checkpoint()` runs after each checkpoint (the shell
    commits a fresh sweep folder then: it is resumable). The folder goes once every cell has its
    summary."""
    cfg = program_config(cs)
    gdir = group_dir(sweep_dir, [c.name for c in cs])
    start, before_s = 0, 0.0
    if resume:
        driver.check(gdir)  # the checkpoint belongs to this program's config (else one line)
        state, meta = wait_for(lambda: driver.restore(gdir), stop, "while restoring the group's "
                               "checkpoint; the sweep folder is unchanged")
        start, before_s = int(meta["step"]), float(meta.get("train_seconds", 0.0))
        dirs = [cell_dir(sweep_dir, c) for c in cs]
        for d, n in zip(dirs, meta["metric_rows"]):
            _truncate_rows(d, int(n))
        written = [int(n) for n in meta["metric_rows"]]
        live = np.array([cell_status(sweep_dir, c) != "failed" for c in cs])
    else:
        state = wait_for(driver.start, stop, "before the group's first chunk")
        start_group(sweep_dir, cs)
        dirs = [start_cell(sweep_dir, c) for c in cs]
        written = [0] * len(cs)
        live = np.ones(len(cs), dtype=bool)
    files = [TrackedFile(d / "metrics.jsonl") for d in dirs]  # recorded in the cell's manifest
    steps_per_chunk = driver.steps_per_chunk
    timing = {"compile_seconds": round(driver.compile_seconds, 2), "group_size": len(cs),
              "device": str(jax.devices()[0]), "runtime": provenance.record()}

    def base_summary(c: Cell) -> dict[str, Any]:
        return {"env": cfg.env, "num_options": c.config.num_options, "setting": c.setting,
                "seeds": [c.seed], **timing}

    def on_chunk(done: int, metrics: dict[str, np.ndarray], finite: dict[str, np.ndarray]):
        first_bad: dict[int, str] = {}  # element -> the first non-finite metric
        for k, idx in nonfinite_seeds(finite, list(range(len(cs)))).items():
            for i in idx:
                first_bad.setdefault(i, k)
        for i in np.nonzero(live)[0]:
            if i in first_bad:
                live[i] = False
                files[i].close()
                write_summary(dirs[i], {**base_summary(cs[i]), "status": "failed",
                                         "error": f"non-finite {first_bad[i]} in the updates up to env "
                                                  f"step {done * steps_per_chunk}",
                                         "env_steps_per_seed": done * steps_per_chunk})
                continue
            mine = {k: np.asarray(v)[i:i + 1] for k, v in metrics.items()}  # [1, iters, ...]
            if cs[i].config.option_width != cfg.option_width:  # packed: [O] metrics cut to this k
                mine = cut_options(mine, cs[i].config.option_width, axis=2)
            rows = metric_rows(mine, [cs[i].seed])
            for r in rows:
                files[i].write(json.dumps(r) + "\n")
            files[i].flush()
            written[i] += len(rows)
        return live

    t_session = time.perf_counter()

    def save(done: int, state: Any) -> None:
        if done >= driver.n_chunks:
            return  # the end: the summaries follow at once, the group folder goes
        driver.save(gdir, done, state, {
            "metric_rows": list(written), "config": to_dict(cfg), "cells": [c.name for c in cs],
            "train_seconds": before_s + time.perf_counter() - t_session})
        for f in files:
            f.mark()  # the rows up to this checkpoint, provably oc-jax's
        on_checkpoint()

    try:
        loop = drive(driver, state, stop, on_chunk=on_chunk, start=start, save=save, progress=progress)
    finally:
        for f in files:
            f.close()
    if loop.interrupted is not None:
        return loop.interrupted
    steps = loop.done * steps_per_chunk
    train_s = before_s + loop.train_seconds
    for i in np.nonzero(live)[0]:
        rows = read_metrics(dirs[i])
        write_summary(dirs[i], {
            **base_summary(cs[i]), "status": "done", "env_steps_per_seed": steps,
            "final_return": {str(k): v for k, v in final_returns(rows, [cs[i].seed]).items()},
            "train_seconds": round(train_s, 2),
            "steps_per_second": round(len(cs) * (loop.done - start) * steps_per_chunk
                                      / max(loop.train_seconds, 1e-9), 1),
            "resumed_from_chunk": start if resume else None})
    remove_group(gdir)
    return None


def _run_host_cell(sweep_dir: Path, c: Cell, progress: bool) -> int | None:
    """One host-env cell as `oc-jax train` runs it; a cut-off cell with a checkpoint resumes from it
    (host runs checkpoint like device runs). Returns the signal number if interrupted."""
    d = cell_dir(sweep_dir, c)
    resume = (d / "config.yaml").is_file() and checkpoint.latest(d) is not None
    try:
        try:
            if not resume and d.exists():
                clear_folder(d, "sweep cell")  # this sweep's own cut-off cell: rerun from scratch
            s = run(c.config, d, progress=progress, resume=resume)
        except Finished:  # trained to the end, stopped before its summary: rerun from scratch
            clear_folder(d, "sweep cell")
            s = run(c.config, d, progress=progress)
    except NumericalError as e:
        d.mkdir(parents=True, exist_ok=True)
        write_summary(d, {"env": c.config.env, "num_options": c.config.num_options,
                           "setting": c.setting, "seeds": [c.seed], "status": "failed",
                           "error": str(e)})
        return None
    if "interrupted" in s:
        return int(s["interrupted"])
    s = {k: v for k, v in s.items() if k != "out_dir"}
    write_summary(d, {**s, "setting": c.setting, "status": "done", "group_size": 1,
                       "final_return": {str(k): v for k, v in s["final_return"].items()}})
    return None


def default_compile_workers(n_groups: int) -> int:
    """Compile the next programs while one trains on an accelerator; on a CPU, one thing at a time."""
    if jax.default_backend() == "cpu":
        return 0
    return max(1, min(n_groups, 4, (os.cpu_count() or 2) // 2))


def run_sweep(spec: SweepSpec | None, out_dir: str | Path, *, resume: bool = False,
              overwrite: bool = False, only: dict[str, str] | None = None, progress: bool = True,
              compile_workers: int | None = None, pack: bool = True,
              on_cell_done: CellDone | None = None) -> dict[str, Any]:
    """Run every pending cell of the sweep (those matching `only`); returns counts and the folder.
    `pack` (default) runs cells that differ only in num_options as one padded program.
    `on_cell_done(out_dir, spec)` runs after each finished cell and at the end (the shell passes
    `oc_jax.report.sweeps.write_table`, which writes cells.csv).

    Fresh (`resume=False`): creates `out_dir` (refusing a non-empty one unless `overwrite` and it is
    an oc-jax run or sweep folder) and writes sweep.yaml. `resume=True`: reads `out_dir`/sweep.yaml
    and skips finished cells. A signal before the first cell finished raises `loop.Interrupted`
    (a fresh sweep's folder rolled back); after it, the summary's "interrupted" names the signal."""
    configure_runtime()
    out = Path(out_dir)
    with StopSignal() as stop:
        if resume:
            spec = read_spec(out)
        elif spec is None:
            raise SweepError("no sweep spec given")
        only = only or {}
        every = cells(spec)
        chosen = select(every, only)
        if stop.signum is not None:
            raise Interrupted(stop.signum, "before the sweep folder was created")
        claim = lock = None
        if resume:
            check_rerun(out, [c for c in chosen if cell_status(out, c) == "pending"])  # else one line
            lock = lock_existing(out, "sweep folder")
        else:
            claim = claim_folder(out, overwrite, what="sweep folder", kind="sweep")
        try:
            if claim is not None:
                write_spec(spec, out)
            return _run_cells(spec, out, every, chosen, claim, stop, progress, compile_workers,
                              pack, on_cell_done or (lambda out, spec: None))
        except BaseException as e:
            if claim is not None:
                claim.rollback()  # no-op once a cell has finished (committed)
            if no_space(e) is not None:
                raise out_of_space(e, _kept(out, claim)) from e
            raise
        finally:
            for held in (claim, lock):
                if held is not None:
                    held.release()


def _kept(out: Path, claim: Claim | None) -> str:
    """After a write failed for want of space: what the sweep folder holds and how to go on."""
    if claim is not None and not claim.committed:
        return ("no cell had finished or checkpointed, so " + (
            f"the sweep folder '{out}' was put back as it was" if claim.aside is not None else
            "the new sweep folder was removed" if not out.exists() else f"'{out}' holds no cell"))
    return (f"the sweep's finished cells and checkpoints are kept; free space, then: oc-jax sweep "
            f"--resume {out}")


def _run_cells(spec: SweepSpec, out: Path, every: list[Cell], chosen: list[Cell], claim: Claim | None,
               stop: StopSignal, progress: bool, compile_workers: int | None, pack: bool,
               on_cell_done: CellDone) -> dict[str, Any]:
    pending = [c for c in chosen if cell_status(out, c) == "pending"]
    # groups cut off mid-run resume whole from their checkpoints; the other pending cells regroup
    by_name = {c.name: c for c in chosen}
    status = {c.name: cell_status(out, c) for c in chosen}
    cut: list[list[Cell]] = []
    for gdir, names in cut_groups(out):
        if (all(n in by_name for n in names) and any(status[n] == "pending" for n in names)
                and not any(status[n] == "done" for n in names) and checkpoint.latest(gdir) is not None):
            cut.append([by_name[n] for n in names])
    in_cut = {c.name for g in cut for c in g}
    todo = cut + groups([c for c in pending if c.name not in in_cut], pack)
    resumed = {id(g) for g in cut}
    device = [g for g in todo if not is_host_env(g[0].config.env)]
    host = [g for g in todo if is_host_env(g[0].config.env)]
    workers = default_compile_workers(len(device)) if compile_workers is None else compile_workers
    t0 = time.perf_counter()
    interrupted = None
    pool = futures.ThreadPoolExecutor(workers) if workers > 0 and device else None
    drivers = [_driver(g) for g in device]

    def finished_one() -> None:
        on_cell_done(out, spec)
        if claim is not None:
            claim.commit()  # a cell of the new sweep is finished: a replaced folder goes now

    try:
        jobs = [pool.submit(d.compile) for d in drivers] if pool else [None] * len(device)
        for g, driver, job in zip(device, drivers, jobs):
            what = f"while compiling the program of {g[0].name} and {len(g) - 1} more cell(s)"
            wait_for(job.result if job is not None else driver.compile, stop, what)
            interrupted = _run_group(out, g, driver, progress, stop, resume=id(g) in resumed,
                                     on_checkpoint=claim.commit if claim is not None else lambda: None)
            driver.program = None  # free the program before the next one runs
            if interrupted is not None:
                break
            finished_one()
        if interrupted is None:
            for g in host:
                for c in g:
                    interrupted = _run_host_cell(out, c, progress)
                    if interrupted is not None:
                        break
                    finished_one()
                if interrupted is not None:
                    break
        if interrupted is not None and claim is not None and not claim.done:
            raise Interrupted(interrupted, "before the first cell finished; the sweep folder was "
                              + ("put back" if claim.aside is not None else "removed"))
    finally:
        if pool is not None:
            pool.shutdown(wait=interrupted is None and stop.signum is None, cancel_futures=True)
    on_cell_done(out, spec)
    status = [cell_status(out, c) for c in every]
    summary = {"out_dir": str(out), "cells": len(every), "ran": len(pending),
               "skipped": len(chosen) - len(pending), "done": status.count("done"),
               "failed": status.count("failed"), "pending": status.count("pending"),
               "wall_seconds": round(time.perf_counter() - t0, 1), "interrupted": interrupted}
    if interrupted is None and stop.signum is not None:  # the signal came after the last chunk
        summary.update(interrupted=stop.signum, finished=True)
    return summary
