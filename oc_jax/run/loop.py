"""The one host loop: run folder, progress, signals, checkpoint cadence; its files by `RunWriter`.

`train(driver, out_dir, ...)` runs any `Driver` (oc_jax/run/drivers.py: the device driver's
compiled vmapped chunks, or the host driver's gymnasium stepping) and owns everything around it,
in this order:

1. SIGINT/SIGTERM handlers that only set a flag (`StopSignal`) are installed first, so no
   KeyboardInterrupt is ever raised inside JAX/XLA (that left XLA's state half-torn and the
   interpreter segfaulted on exit, 139, when Ctrl-C came during a compile);
2. `driver.check(...)`: cheap checks of the config, env and (on resume) checkpoint, before any
   folder exists; a finished run given to `--resume` raises `Finished` and nothing is touched;
3. the run folder is claimed (`folders.claim_folder`): created, marked as oc-jax's and locked (one
   writer), or on `--overwrite` an existing marked oc-jax run or sweep folder is renamed aside to
   `.<name>.replaced-<pid>` (anything else is refused); a resumed folder is locked;
4. the compile (`driver.start()` / `driver.restore()`) runs in a worker thread while the main
   thread waits for it or for a signal; a signal there raises `Interrupted`: the claimed folder is
   rolled back (removed; a replaced one renamed back) -- no folder, or the untouched old one;
5. the loop (`drive`) over loop steps (one `driver.chunk` call: a compiled chunk of updates on the
   device, one update on the host; `Driver` names the units): the non-finite guard, then each loop
   step's metrics handed to the run's `RunWriter` (oc_jax/run/writer.py: metrics.jsonl,
   TensorBoard, the process log, the check that the folder is still the run's and writable, else
   one line: `RunDirError`); checkpoints through the driver every `driver.checkpoint_every` loop
   steps, at the end and at the loop-step boundary after a signal. The first checkpoint commits
   the claim (the replaced run is deleted only then); any failure before it rolls the claim back;
6. through the `curve` callback the shell passes, reward_curve.png, then summary.json (the
   writer's, atomic; last, so a folder with summary.json holds every file of the run; neither on
   interruption: the folder stays resumable). A resume first checks that metrics.jsonl agrees with
   the checkpoint (`checkpoint.check_metrics`) and drops its rows past it; a resume from the final
   checkpoint trains nothing and writes the two.

A write that finds no space (`boundary.no_space`) ends `train` with a `folders.NoSpaceError` saying
what is kept, after the rollback (`_kept`): no folder or the replaced one put back before the first
checkpoint, else the checkpoint to resume from.

`drive` (the loop alone) is also what a sweep group runs, with its own per-cell writer.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import jax
import numpy as np
import yaml
from tqdm import tqdm

from oc_jax.boundary import no_space
from oc_jax.core.config import Config, to_dict
from oc_jax.run import checkpoint, provenance, sharding
from oc_jax.run.folders import (
    CONFIG_FILE,
    Claim,
    RunDirError,
    check_resumable,
    claim_folder,
    lock_existing,
    out_of_space,
    write_text,
)
from oc_jax.run.metrics import final_returns
from oc_jax.run.signals import StopSignal
from oc_jax.run.writer import SUMMARY_FILE, RunWriter

Curve = Callable[[list[dict[str, Any]], Path, str], Any]  # (metric rows, png path, title)


class NumericalError(RuntimeError):
    """Losses, advantages, Q_U targets or parameters went non-finite (one line)."""


class Interrupted(Exception):
    """SIGINT/SIGTERM before the first checkpoint: the claimed folder was rolled back.

    `worker` is the compile thread if it was still running (the CLI then leaves with `os._exit`,
    so that the interpreter is not torn down under a running XLA compile)."""

    def __init__(self, signum: int, what: str, worker: threading.Thread | None = None):
        super().__init__(f"stopped (signal {signum}) {what}")
        self.signum, self.worker = signum, worker


class Finished(Exception):
    """`--resume` on a run whose last checkpoint is its final one: nothing to do, nothing changed."""


def default_out_dir(config: Config) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{config.env}-{config.num_options}opt-{stamp}".replace(":", "_").replace("/", "_")
    return Path("runs") / name


# --- non-finite guard ----------------------------------------------------------------------------
def finite_by_seed(metrics: dict[str, np.ndarray], params_ok: np.ndarray) -> dict[str, np.ndarray]:
    """Per metric that must be finite, a [B] bool array (episode_return may be NaN: no episode).

    metrics: {name: [B, iters]}; params_ok: [B] bool (all parameters finite)."""
    checks = {k: np.all(np.isfinite(np.asarray(v, dtype=float)), axis=1)
              for k, v in metrics.items() if k.startswith(("loss/", "adv/", "q_u/"))}
    checks["params"] = np.asarray(params_ok, bool)
    return checks


def nonfinite_seeds(finite: dict[str, np.ndarray], seeds: list[int]) -> dict[str, list[int]]:
    """Which seeds went non-finite, per metric: {metric: [seed, ...]} (empty: all finite).

    `finite` is `finite_by_seed(metrics, params_ok)` of one chunk ({metric: [B] bool}); `seeds`
    names the B elements. A sweep marks the union of these seeds failed."""
    return {k: [seeds[i] for i in np.flatnonzero(~np.asarray(v, bool))]
            for k, v in finite.items() if not np.all(v)}


def check_finite(finite: dict[str, np.ndarray], seeds: list[int], env_step: int, run_dir: Path,
                 unit: str = "chunk") -> None:
    """Raise NumericalError (one line: metric, seed(s), env step, last good checkpoint) if any seed
    went non-finite. `unit` names what the run's checkpoint steps count (chunks; updates on host)."""
    bad = nonfinite_seeds(finite, seeds)
    if bad:
        k, bad_seeds = next(iter(bad.items()))
        last = checkpoint.latest(run_dir)
        raise NumericalError(
            f"non-finite {k} for seed(s) {bad_seeds} in the updates up to env step {env_step}; "
            f"stopped. Last good checkpoint: "
            f"{'none' if last is None else f'{unit} {last} in {Path(run_dir) / checkpoint.CKPT_DIR}'}")


# --- signals (StopSignal: oc_jax/run/signals.py) ----------------------------------------------
def wait_for(fn: Callable[[], Any], stop: StopSignal, what: str) -> Any:
    """`fn()` in a worker thread (a compile: seconds to minutes); returns its result. A signal
    meanwhile raises `Interrupted(..., worker=thread)` at once, without waiting for XLA."""
    if stop.signum is not None:
        raise Interrupted(stop.signum, what)
    box: dict[str, Any] = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001  (re-raised in the main thread)
            box["error"] = e

    t = threading.Thread(target=target, name="oc-jax-compile")
    t.start()
    while t.is_alive():
        t.join(0.05)
        if stop.signum is not None and t.is_alive():
            raise Interrupted(stop.signum, what, worker=t)
    if "error" in box:
        raise box["error"]
    return box["value"]


# --- drivers -------------------------------------------------------------------------------------
class Driver(Protocol):
    """What the loop drives. Two units, named apart:

    * a *loop step*: one call of `chunk`, `steps_per_chunk` env steps per seed for each of the
      `len(seeds)` vmapped elements. On the device driver it is one compiled call of
      `train_chunk`, i.e. one config chunk; on the host driver it is one update.
    * a *config chunk*: `Config.chunk_iterations` updates, the unit of the config's
      `checkpoint_every` and of `stop_after`; it is `stop_scale` loop steps (1 on the device,
      `chunk_iterations` on the host).

    The fields and methods below (`n_chunks`, `steps_per_chunk`, `chunk`, `checkpoint_every`)
    count loop steps, whatever their names say; a checkpoint's step counts loop steps too (named
    by `unit`)."""

    config: Config
    seeds: list[int]  # names of the B elements (rows of metrics.jsonl carry them)
    unit: str  # what a checkpoint step counts: "chunk" (device: a loop step) or "update" (host)
    n_chunks: int  # loop steps of the whole run
    steps_per_chunk: int  # env steps per element per loop step
    checkpoint_every: int  # loop steps between checkpoints (0: only at the end / on a signal)
    stop_scale: int  # loop steps per config chunk (`stop_after` counts config chunks)
    desc: str  # progress bar label
    title: str  # reward curve title
    compile_seconds: float  # set by start / restore

    def check(self, out: Path | None) -> None:
        """Cheap checks before any folder is made; `out` is the run folder on resume (its latest
        checkpoint must exist and belong to the config), else None."""

    def start(self) -> Any:
        """Compile and initialise -> state."""
    def restore(self, out: Path) -> tuple[Any, dict[str, Any]]:
        """Compile and restore the latest checkpoint of `out` -> (state, meta)."""

    def chunk(self, state: Any) -> tuple[Any, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """One loop step -> (state, metrics {name: [B, iters]}, finite {name: [B] bool}); iters:
        the updates of this loop step (`chunk_iterations` on the device, 1 on the host)."""
    def save(self, out: Path, step: int, state: Any, meta: dict[str, Any]) -> None:
        """Checkpoint `step` (loop steps done) with `meta` (+ the driver's own fields)."""

    def summary(self, start: int, resumed: bool) -> dict[str, Any]:
        """Driver fields of summary.json (device, mesh, host timings, resumed_from_...)."""
    def close(self) -> None: ...


class LoopResult(NamedTuple):
    state: Any
    done: int  # loop steps done in total (including those before a resume)
    interrupted: int | None  # signal number (0: stop_after), None if it ran to the end
    train_seconds: float


def drive(driver: Driver, state: Any, stop: StopSignal, *,
          on_chunk: Callable[[int, dict[str, np.ndarray], dict[str, np.ndarray]], np.ndarray],
          start: int = 0, save: Callable[[int, Any], None] | None = None, progress: bool = True,
          stop_after: int | None = None) -> LoopResult:
    """The loop over loop steps (`Driver`: one `driver.chunk` call each), each run by the driver,
    then checked on the host.

    After each loop step, `on_chunk(done, metrics, finite)` gets its metrics ([B, iters] numpy)
    and the per-element finite checks ({name: [B] bool}); it writes rows, may raise, and returns the
    [B] mask of elements still running (the loop ends early when none is). `save(done, state)` is
    called every `driver.checkpoint_every` loop steps, at the end and after a signal (then the loop
    stops). `stop_after=k` stops after k config chunks (k * `driver.stop_scale` loop steps) as if
    interrupted (signal 0)."""
    n_chunks, steps = driver.n_chunks, driver.steps_per_chunk
    batch = len(driver.seeds)
    bar = None
    if progress and sharding.is_main_process():

        bar = tqdm(total=n_chunks * steps, initial=start * steps, unit="step", unit_scale=True,
                   desc=driver.desc)
    last_return = float("nan")
    interrupted = None
    t_train = time.perf_counter()
    done = start
    try:
        for done in range(start + 1, n_chunks + 1):
            state, metrics, finite = driver.chunk(state)
            live = np.asarray(on_chunk(done, metrics, finite), dtype=bool)
            with warnings.catch_warnings():  # no episode ended in this chunk -> NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                ret = np.nanmean(np.asarray(metrics["episode_return"], dtype=float)[live]) \
                    if live.any() else np.nan
            last_return = ret if np.isfinite(ret) else last_return
            if bar is not None:
                bar.update(steps)
                sps = batch * (done - start) * steps / (time.perf_counter() - t_train)
                bar.set_postfix(ret=f"{last_return:.1f}", sps=f"{sps:.0f}")
            if not live.any():
                break
            if stop_after is not None and done - start >= stop_after * driver.stop_scale \
                    and done < n_chunks:
                stop.signum = 0
            if sharding.any_process(stop.signum is not None) and stop.signum is None:
                stop.signum = 15  # another process was signalled: checkpoint and stop together
            if save is not None and (done == n_chunks or stop.signum is not None or (
                    driver.checkpoint_every and done % driver.checkpoint_every == 0)):
                save(done, state)
            if stop.signum is not None:
                interrupted = stop.signum
                break
    finally:
        if bar is not None:
            bar.close()
    return LoopResult(state, done, interrupted, time.perf_counter() - t_train)


def _claim_collectively(out: Path, overwrite: bool, config: Config) -> Claim | None:
    """Process 0 claims the folder (marked, locked) and writes config.yaml; every process stops on
    its error."""
    claim, error = None, None
    if sharding.is_main_process():
        try:
            claim = claim_folder(out, overwrite)
            write_text(out / CONFIG_FILE, yaml.safe_dump(to_dict(config), sort_keys=False))
        except RunDirError as e:
            error = e
        except OSError as e:
            if claim is not None:
                claim.rollback()
            if no_space(e) is None:
                error = RunDirError(f"run folder '{out}': cannot be written ({e.strerror})")
            elif claim is None:  # the folder could not be made: claim_folder says what is left
                error = e
            else:
                error = out_of_space(e, f"no checkpoint had been written, so {_rolled_back(claim, out)}")
    if sharding.any_process(error is not None):
        raise error or RunDirError(f"process 0 could not prepare run folder '{out}'")
    return claim


def train(driver: Driver, out_dir: str | Path | None = None, overwrite: bool = False,
          progress: bool = True, resume: bool = False, stop_after: int | None = None,
          curve: Curve | None = None) -> dict[str, Any]:
    """Run `driver` into a run folder (see the module docstring for the order); -> the summary.

    Interrupted after the loop started: the summary with "interrupted" (a checkpoint was written,
    the folder resumes). Before that: `Interrupted` (folder rolled back). `resume=True` continues
    `out_dir` from its latest checkpoint, bit-identically; `Finished` if there is nothing left.
    `curve(rows, path, title)` draws reward_curve.png at the end (the shell passes
    `oc_jax.report.plots.plot_curve`; None: no figure)."""
    config = driver.config
    main_process = sharding.is_main_process()
    with StopSignal() as stop:
        claim = lock = None
        try:
            if resume:
                out = Path(out_dir)
                last = checkpoint.latest(out) if (out / checkpoint.CKPT_DIR).is_dir() else None
                if last is not None and last >= driver.n_chunks and (out / SUMMARY_FILE).is_file():
                    raise Finished(f"run '{out}' already finished ({last * driver.steps_per_chunk} env "
                                   f"steps per seed, {driver.unit} {last} of {driver.n_chunks}); "
                                   "nothing to resume, nothing changed")
                check_resumable(out)
                driver.check(out)
            else:
                driver.check(None)
                if out_dir is None and jax.process_count() > 1:
                    raise RunDirError("a multi-process run needs --out (one folder on a filesystem "
                                      "every process sees)")
                out = Path(out_dir or default_out_dir(config))
            if stop.signum is not None:
                raise Interrupted(stop.signum, "before the run folder was created")
            if resume:
                lock = lock_existing(out) if main_process else None
            else:
                claim = _claim_collectively(out, overwrite, config)
            summary = _train(driver, out, claim, stop, progress, resume, stop_after, main_process,
                             curve)
            if stop.signum and "interrupted" not in summary:  # a signal after the final checkpoint:
                summary["interrupted"] = stop.signum  # the run is whole, and the exit says 128 + N
                summary["finished"] = True
            return summary
        except BaseException as e:
            if claim is not None:
                claim.rollback()  # no-op once committed (after the first checkpoint)
            if no_space(e) is not None and (claim is not None or lock is not None):
                raise out_of_space(e, _kept(out, claim, driver)) from e
            raise
        finally:
            if claim is not None:
                claim.release()
            if lock is not None:
                lock.release()
            driver.close()


def _rolled_back(claim: Claim, out: Path) -> str:
    """What a rolled-back claim left: the old folder put back, or the new one removed."""
    if claim.aside is not None:
        return f"the run folder '{out}' was put back as it was"
    return "the new run folder was removed" if not out.exists() else f"'{out}' holds no checkpoint"


def _kept(out: Path, claim: Claim | None, driver: Driver) -> str:
    """After a write failed for want of space: what the run folder holds and how to go on (the
    clause after "nothing was lost: ")."""
    if claim is not None and not claim.committed:
        return f"no checkpoint had been written, so {_rolled_back(claim, out)}"
    try:
        last = checkpoint.latest(out)
    except checkpoint.CheckpointError:
        last = None
    go_on = f"free space, then: oc-jax train --resume {out}"
    if last is None:
        return f"the run folder '{out}' is kept; {go_on}"
    if last >= driver.n_chunks:
        return (f"the training is done and its final checkpoint ({driver.unit} {last}) is kept; "
                f"{go_on} (it writes the rest)")
    return f"checkpoint {driver.unit} {last} of {driver.n_chunks} is kept; {go_on}"


def _train(driver: Driver, out: Path, claim: Claim | None, stop: StopSignal, progress: bool,
           resume: bool, stop_after: int | None, main_process: bool,
           curve: Curve | None) -> dict[str, Any]:
    """Restore or start, then drive the loop steps: each one's metrics go to the run's writer
    (oc_jax/run/writer.py), checkpoints through the driver; then the summary."""
    config, seeds, steps, unit = driver.config, driver.seeds, driver.steps_per_chunk, driver.unit
    what = "during the compile; " + ("the run folder is unchanged" if resume else
                                     "the run folder was removed" if claim is None or claim.aside is None
                                     else "the replaced run folder was put back")
    start, meta = 0, None
    if resume:
        state, meta = wait_for(lambda: driver.restore(out), stop, what)
        start = int(meta["step"])
    else:
        state = wait_for(driver.start, stop, what)
    if stop.signum is not None:
        raise Interrupted(stop.signum, what)
    writer = RunWriter(out, seeds, unit=unit, main=main_process, resume=resume, meta=meta,
                       tensorboard=config.tensorboard,
                       on_lost=None if claim is None else claim.abandon)
    try:
        writer.log(f"process {jax.process_index()}/{jax.process_count()}: local devices "
                   f"{[str(d) for d in jax.local_devices()]}; {'resume' if resume else 'start'}")
        writer.log(f"compiled in {driver.compile_seconds:.1f} s")

        def on_chunk(done: int, metrics: dict[str, np.ndarray], finite: dict[str, np.ndarray]):
            check_finite(finite, seeds, done * steps, out, unit=unit)
            writer.append(done, metrics, done * steps)
            return np.ones(len(seeds), dtype=bool)

        def save(done: int, state: Any) -> None:
            writer.check(done)
            try:
                driver.save(out, done, state, {"metric_rows": writer.rows, "config": to_dict(config)})
            except Exception:
                writer.check(done)  # the folder went during the write: that is the one line
                raise
            if claim is not None and main_process:
                claim.commit()  # the new run is resumable now: the replaced one goes
            writer.mark()  # the appended files' records follow (a failure leaves the last: still ours)

        loop = drive(driver, state, stop, on_chunk=on_chunk, start=start, save=save,
                     progress=progress, stop_after=stop_after)
    except BaseException:
        writer.close(final=False)
        raise
    writer.close(final=loop.interrupted is None,  # interrupted: the resume appends to metrics.jsonl
                 last_line=f"{'stopped' if loop.interrupted is not None else 'done'} after {unit} "
                           f"{loop.done}, {loop.train_seconds:.1f} s of training")
    if not main_process:
        return {"out_dir": str(out), "process": jax.process_index(),
                **({"interrupted": int(loop.interrupted)} if loop.interrupted is not None else {})}
    rows = writer.read_rows()
    summary = _summary(driver, loop, start, resume, rows)
    summary["out_dir"] = str(out)
    if loop.interrupted is not None:
        summary["interrupted"] = int(loop.interrupted)
        return summary
    if curve is not None:
        curve(rows, out / "reward_curve.png", driver.title)
    writer.write_summary(summary)  # last: a run with summary.json has every file it writes
    return summary


def _summary(driver: Driver, loop: LoopResult, start: int, resume: bool,
             rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The fields of summary.json: the run, its timings, each seed's final return, the driver's."""
    config, seeds, steps = driver.config, driver.seeds, driver.steps_per_chunk
    extra = driver.summary(start, resume)
    done_steps = (loop.done - start) * steps * len(seeds)
    return {
        "env": config.env, "num_options": config.num_options, "seeds": seeds,
        "env_steps_per_seed": loop.done * steps,
        "compile_seconds": round(driver.compile_seconds, 2),
        "train_seconds": round(loop.train_seconds, 2),
        "steps_per_second": round(done_steps / max(loop.train_seconds, 1e-9), 1),
        "final_return": final_returns(rows, seeds), "device": str(jax.devices()[0]),
        "runtime": provenance.record(), **extra,
    }
