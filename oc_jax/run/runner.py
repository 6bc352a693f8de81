"""The thin host shell around the compiled program: run folder, progress bar, metrics, plot.

`run(config, out_dir)` compiles `init` and `train_chunk` once (seeds vmapped), then loops over
chunks: each call runs `config.chunk_iterations` updates on the device, after which the host pulls
that chunk's metrics, appends them per seed to `metrics.jsonl` (and TensorBoard, if enabled),
and updates the progress bar. Nothing in the loop changes shapes, so nothing recompiles. At the
end it writes `summary.json` and `reward_curve.png`. The run folder also holds the resolved
`config.yaml`; an existing non-empty folder is refused unless `overwrite=True`.

Devices: `compile_program` places the batch on the (seed, env) mesh of `config.devices`
(oc_jax/run/sharding.py; one device gives a trivial mesh, the same code path). With several processes
(`jax.distributed`), every process runs the loop (chunks, checkpoints and metric fetches are
collective) but only process 0 writes `metrics.jsonl`, `summary.json`, the plot, TensorBoard files
and the progress bar; each process appends its own lines to `logs/process_<i>.log`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from oc_jax.core.config import Config, to_dict
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.registry import is_host_env
from oc_jax.run import sharding


class RunDirError(ValueError):
    pass


def prepare_run_dir(out_dir: str | Path, overwrite: bool = False, what: str = "run folder",
                    hint: str = "choose another --out or pass --overwrite",
                    error: type[Exception] = RunDirError) -> Path:
    """Create an empty folder; an existing non-empty one is replaced only with `overwrite`."""
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise error(f"{what} '{out}' already exists and is not empty: {hint}")
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def default_out_dir(config: Config) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{config.env}-{config.num_options}opt-{stamp}"


def _to_py(x: Any) -> Any:
    x = np.asarray(x)
    if x.ndim == 0:
        v = x.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return [_to_py(v) for v in x]


def metric_rows(metrics: dict[str, np.ndarray], seeds: list[int]) -> list[dict[str, Any]]:
    """[seeds, iters] metric arrays -> one JSON-able row per (seed, update)."""
    n_iter = np.asarray(metrics["env_steps"]).shape[1]
    rows = []
    for i, seed in enumerate(seeds):
        for t in range(n_iter):
            rows.append({"seed": seed, **{k: _to_py(np.asarray(v)[i, t]) for k, v in metrics.items()}})
    return rows


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    with open(Path(run_dir) / "metrics.jsonl") as f:
        return [json.loads(line) for line in f if line.strip()]


def forward_fill(values: np.ndarray) -> np.ndarray:
    """Carry the last finite value forward (updates in which no episode ended log NaN)."""
    out = np.array(values, dtype=float)
    for i in range(1, len(out)):
        if not np.isfinite(out[i]):
            out[i] = out[i - 1]
    return out


def final_returns(rows: list[dict[str, Any]], seeds: list[int]) -> dict[int, float | None]:
    """Last logged episode return per seed (forward-filled over updates where none ended)."""
    final = {}
    for seed in seeds:
        y = forward_fill(np.array([np.nan if r["episode_return"] is None else r["episode_return"]
                                   for r in rows if r["seed"] == seed]))
        final[seed] = float(y[-1]) if len(y) and np.isfinite(y[-1]) else None
    return final


def plot_curve(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    curves = []
    for seed in sorted({r["seed"] for r in rows}):
        rs = [r for r in rows if r["seed"] == seed]
        x = np.array([r["env_steps"] for r in rs])
        y = forward_fill(np.array([np.nan if r["episode_return"] is None else r["episode_return"]
                                   for r in rs]))
        curves.append(y)
        ax.plot(x, y, lw=0.8, alpha=0.4)
    ys = np.array(curves)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ax.plot(x, np.nanmean(ys, 0), color="k", lw=2, label=f"mean of {len(curves)} seed(s)")
    ax.set_xlabel("env steps (per seed)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_curves(ax, stats: dict[str, Any], colors: dict[str, Any] | None = None) -> None:
    """Draw {label: stats.CurveStats} on `ax`: binned mean over seeds and its 95 % bootstrap band."""
    for label, cs in stats.items():
        n = len(cs.seeds)
        color = (colors or {}).get(label)
        (line,) = ax.plot(cs.edges, cs.mean, lw=1.8, color=color, label=f"{label} (n={n})")
        if n >= 2:
            ax.fill_between(cs.edges, cs.lo, cs.hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("env steps (per seed)")
    ax.set_ylabel("episode return")
    ax.grid(alpha=0.3)


def plot_curves(curves: dict[str, list[dict[str, Any]]], path: str | Path, title: str,
                total_steps: int | None = None, bin_steps: int | None = None) -> dict[str, Any]:
    """Labelled groups of metric rows (several seeds each) -> one PNG (and PDF if path ends .pdf):
    curves binned over `bin_steps` env steps (the paper's 5000), mean and 95 % bootstrap band over
    seeds. Returns {label: stats.CurveStats}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oc_jax.report import stats

    bin_steps = bin_steps or stats.BIN_STEPS
    cs = {k: stats.curve_stats(v, total_steps, bin_steps) for k, v in curves.items() if v}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw_curves(ax, cs)
    ax.set_title(title, fontsize=10)
    if cs:
        ax.legend(fontsize=8)
    ax.text(0.99, 0.01, f"{bin_steps}-step bins; band: 95% bootstrap CI of the mean",
            transform=ax.transAxes, ha="right", va="bottom", fontsize=7, alpha=0.7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return cs


class NumericalError(RuntimeError):
    pass


def _finite_by_seed(metrics: dict[str, np.ndarray], params_ok: np.ndarray) -> dict[str, np.ndarray]:
    """Per metric that must be finite, a [seeds] bool array (episode_return may be NaN: no episode)."""
    checks = {k: np.all(np.isfinite(np.asarray(v, dtype=float)), axis=1)
              for k, v in metrics.items() if k.startswith(("loss/", "adv/", "q_u/"))}
    checks["params"] = np.asarray(params_ok, bool)
    return checks


class _ProcessLog:
    """`RUN_DIR/logs/process_<i>.log`: this process's own timestamped lines (appended on resume)."""

    def __init__(self, out: Path):
        path = out / "logs" / f"process_{jax.process_index()}.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "a")

    def write(self, line: str) -> None:
        self._f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {line}\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def nonfinite_seeds(finite: dict[str, np.ndarray], seeds: list[int]) -> dict[str, list[int]]:
    """Which seeds went non-finite, per metric: {metric: [seed, ...]} (empty: all finite).

    `finite` is `_finite_by_seed(metrics, params_ok)` of one chunk ({metric: [B] bool}; losses,
    advantages, Q_U targets and parameters must be finite; episode_return may be NaN when no
    episode ended); `seeds` names the B elements. A sweep marks the union of these seeds failed."""
    return {k: [seeds[i] for i in np.flatnonzero(~np.asarray(v, bool))]
            for k, v in finite.items() if not np.all(v)}


def check_finite(finite: dict[str, np.ndarray], seeds: list[int], env_step: int, run_dir: Path,
                 unit: str = "chunk") -> None:
    """Raise NumericalError (one line: metric, seed(s), env step, last good checkpoint) if any seed
    went non-finite. `unit` names what the run's checkpoint steps count (chunks; updates on host)."""
    from oc_jax.run import checkpoint

    bad = nonfinite_seeds(finite, seeds)
    if bad:
        k, bad_seeds = next(iter(bad.items()))
        last = checkpoint.latest(run_dir)
        raise NumericalError(
            f"non-finite {k} for seed(s) {bad_seeds} in the updates up to env step {env_step}; "
            f"stopped. Last good checkpoint: "
            f"{'none' if last is None else f'{unit} {last} in {Path(run_dir) / checkpoint.CKPT_DIR}'}")


class _StopSignal:
    """SIGINT/SIGTERM set a flag; the loop checkpoints at the next chunk boundary and exits."""

    def __init__(self):
        self.signum = None

    def __enter__(self):
        import signal

        self._old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handle(self, signum, frame):
        self.signum = signum

    def __exit__(self, *exc):
        import signal

        for s, h in self._old.items():
            signal.signal(s, h)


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
    compile several static shapes at once."""
    t0 = time.perf_counter()
    trainer = make_train(config)
    mesh = sharding.make_mesh(int(np.shape(keys)[0]), config.num_envs, config.devices)
    sharded = sharding.shard_trainer(trainer, mesh, hp_batched)
    abstract = sharded.abstract(keys, hp)
    init_c = sharded.compile_init(keys, hp)
    chunk_c = sharded.compile_chunk(abstract, hp)
    params_finite = jax.jit(jax.vmap(lambda p: jnp.all(jnp.stack(
        [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(p)]))),
        out_shardings=jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
    return Program(trainer, init_c, chunk_c, params_finite, abstract, time.perf_counter() - t0,
                   mesh, sharded)


class LoopResult(NamedTuple):
    state: Any
    done: int  # chunks done in total (including those before a resume)
    interrupted: int | None  # signal number (0: stop_after), None if it ran to the end
    train_seconds: float


def run_chunks(config: Config, program: Program, state: Any, hp: Any, *,
               on_chunk: Callable[[int, dict[str, np.ndarray], dict[str, np.ndarray]], np.ndarray],
               start_chunk: int = 0, save: Callable[[int, Any], None] | None = None,
               desc: str = "", progress: bool = True, stop_after: int | None = None) -> LoopResult:
    """The host loop shared by `run` and the sweep: chunk after chunk on the device, then on the host.

    After each chunk, `on_chunk(done, metrics, finite)` gets the chunk's metrics ([B, iters] numpy)
    and the per-element finite checks ({name: [B] bool}); it writes rows, may raise, and returns the
    [B] mask of elements still running (the loop ends early when none is). `save(done, state)` is
    called every `config.checkpoint_every` chunks, at the end and on SIGINT/SIGTERM (then the loop
    stops). `stop_after=k` stops after k chunks as if interrupted (signal 0).
    """
    n_chunks = config.num_iterations // config.chunk_iterations
    steps_per_chunk = config.chunk_iterations * config.horizon
    batch = int(np.prod(program.abstract_state.env_steps.shape))
    hp = program.sharded.place_hp(hp)
    bar = None
    if progress and sharding.is_main_process():
        from tqdm import tqdm

        bar = tqdm(total=n_chunks * steps_per_chunk, initial=start_chunk * steps_per_chunk,
                   unit="step", unit_scale=True, desc=desc)
    last_return = float("nan")
    interrupted = None
    t_train = time.perf_counter()
    done = start_chunk
    with _StopSignal() as stop:
        for done in range(start_chunk + 1, n_chunks + 1):
            state, metrics = program.chunk(state, hp)
            metrics = sharding.fetch(metrics)  # replicated: every process has them all
            finite = _finite_by_seed(metrics, sharding.fetch(program.params_finite(state.params)))
            live = np.asarray(on_chunk(done, metrics, finite), dtype=bool)
            with warnings.catch_warnings():  # no episode ended in this chunk -> NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                ret = np.nanmean(np.asarray(metrics["episode_return"], dtype=float)[live]) \
                    if live.any() else np.nan
            last_return = ret if np.isfinite(ret) else last_return
            if bar is not None:
                bar.update(steps_per_chunk)
                sps = batch * (done - start_chunk) * steps_per_chunk / (time.perf_counter() - t_train)
                bar.set_postfix(ret=f"{last_return:.1f}", sps=f"{sps:.0f}")
            if not live.any():
                break
            if stop_after is not None and done - start_chunk >= stop_after and done < n_chunks:
                stop.signum = 0
            if sharding.any_process(stop.signum is not None) and stop.signum is None:
                stop.signum = 15  # another process was signalled: checkpoint and stop together
            if save is not None and (done == n_chunks or stop.signum is not None or (
                    config.checkpoint_every and done % config.checkpoint_every == 0)):
                save(done, state)
            if stop.signum is not None:
                interrupted = stop.signum
                break
    train_s = time.perf_counter() - t_train
    if bar is not None:
        bar.close()
    return LoopResult(state, done, interrupted, train_s)


def run(config: Config, out_dir: str | Path | None = None, overwrite: bool = False,
        progress: bool = True, resume: bool = False,
        stop_after: int | None = None) -> dict[str, Any]:
    """Train `config.num_seeds` seeds (vmapped) and write the run folder; returns the summary.

    With `resume=True`, `out_dir` must be a run folder with a checkpoint: training continues from it
    and the result is bit-identical to an uninterrupted run on the same device. `stop_after=k` runs
    at most k chunks in this call, then checkpoints and returns as if interrupted (time-sliced jobs).
    """
    if is_host_env(config.env):  # gym:/pyflyt: envs are stepped on the host (same learner)
        from oc_jax.run.host_train import run_host

        return run_host(config, out_dir, overwrite, progress, resume=resume, stop_after=stop_after)
    from oc_jax.run import checkpoint

    mesh = sharding.make_mesh(config.num_seeds, config.num_envs, config.devices)  # errors before I/O
    main_process = sharding.is_main_process()
    if resume:
        out = Path(out_dir)
    else:
        if out_dir is None and jax.process_count() > 1:
            raise RunDirError("a multi-process run needs --out (one folder on a filesystem every "
                              "process sees)")
        out = Path(out_dir or default_out_dir(config))
        error = None
        if main_process:
            try:
                prepare_run_dir(out, overwrite)
                (out / "config.yaml").write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
            except RunDirError as e:
                error = e
        if sharding.any_process(error is not None):  # every process stops, not only process 0
            raise error or RunDirError(f"process 0 could not prepare run folder '{out}'")
    log = _ProcessLog(out)
    log.write(f"process {jax.process_index()}/{jax.process_count()}: local devices "
              f"{[str(d) for d in jax.local_devices()]}; mesh {sharding.mesh_shape(mesh)} over "
              f"{mesh.devices.size} device(s); {'resume' if resume else 'start'}")
    seeds = list(range(config.seed, config.seed + config.num_seeds))
    hp = config.hparams()
    keys = seed_keys(config.seed, config.num_seeds)
    program = compile_program(config, keys, hp)
    start_chunk, rows_written = 0, 0
    if resume:
        state, meta = checkpoint.restore(out, program.abstract_state)  # onto the mesh shardings
        checkpoint.check_config(meta, config, out)
        start_chunk, rows_written = meta["chunk"], meta["metric_rows"]
        state = program.sharded.place(state)
    else:
        state = jax.block_until_ready(program.init(keys, hp))
    compile_s = program.compile_seconds
    log.write(f"compiled in {compile_s:.1f} s")

    writer = None
    if config.tensorboard and main_process:
        from tensorboardX import SummaryWriter

        writer = SummaryWriter(str(out / "tb"))
    steps_per_chunk = config.chunk_iterations * config.horizon
    written = [rows_written]

    def save(done_chunks: int, state) -> None:
        checkpoint.save(out, done_chunks, state, {
            "chunk": done_chunks, "env_steps": done_chunks * steps_per_chunk,
            "metric_rows": written[0], "config": to_dict(config)})

    metrics_path = out / "metrics.jsonl"
    if resume and main_process:  # drop rows written after the checkpoint, so none is duplicated
        kept = metrics_path.read_text().splitlines(keepends=True)[:rows_written] \
            if metrics_path.exists() else []
        metrics_path.write_text("".join(kept))
    with open(metrics_path, "a") if main_process else open(os.devnull, "w") as f:
        def on_chunk(done: int, metrics: dict[str, np.ndarray], finite: dict[str, np.ndarray]):
            check_finite(finite, seeds, done * steps_per_chunk, out)
            rows = metric_rows(metrics, seeds)
            for r in rows:
                f.write(json.dumps(r) + "\n")
            f.flush()
            written[0] += len(rows)
            log.write(f"chunk {done}: env step {done * steps_per_chunk} per seed")
            if writer is not None:
                for r in rows:
                    for k, v in r.items():
                        if isinstance(v, (int, float)) and k not in ("seed", "env_steps"):
                            writer.add_scalar(f"seed{r['seed']}/{k}", v, r["env_steps"])
            return np.ones(len(seeds), dtype=bool)

        loop = run_chunks(config, program, state, hp, on_chunk=on_chunk, start_chunk=start_chunk,
                          save=save, progress=progress, stop_after=stop_after,
                          desc=f"{config.env} {config.num_options}opt x{config.num_seeds}")
    if writer is not None:
        writer.close()
    done, train_s = loop.done, loop.train_seconds
    log.write(f"{'stopped' if loop.interrupted is not None else 'done'} after chunk {done}, "
              f"{train_s:.1f} s of training")
    log.close()
    if not main_process:
        return {"out_dir": str(out), "process": jax.process_index(),
                **({"interrupted": int(loop.interrupted)} if loop.interrupted is not None else {})}

    rows = read_metrics(out)
    final = final_returns(rows, seeds)
    total_steps = (done - start_chunk) * steps_per_chunk * config.num_seeds
    summary = {
        "env": config.env, "num_options": config.num_options, "seeds": seeds,
        "env_steps_per_seed": done * steps_per_chunk,
        "compile_seconds": round(compile_s, 2), "train_seconds": round(train_s, 2),
        "steps_per_second": round(total_steps / max(train_s, 1e-9), 1),
        "final_return": final, "device": str(jax.devices()[0]),
        "devices": int(mesh.devices.size), "mesh": sharding.mesh_shape(mesh),
        "processes": jax.process_count(),
        "resumed_from_chunk": start_chunk if resume else None,
    }
    summary["out_dir"] = str(out)
    if loop.interrupted is not None:
        summary["interrupted"] = int(loop.interrupted)
        return summary
    (out / "summary.json").write_text(json.dumps({k: v for k, v in summary.items() if k != "out_dir"},
                                                 indent=2))
    plot_curve(rows, out / "reward_curve.png",
               f"{config.env}, {config.num_options} option(s), {config.num_seeds} seed(s)")
    return summary
