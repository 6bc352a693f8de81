"""Seed and hyper-parameter sweeps: a grid of cells, one compiled program per static shape.

A sweep is a base config, a grid of values (`num_options`, traced `HParams` keys such as lr /
epsilon / eta, or other static keys) and a list of seeds. A *cell* is one grid point x one seed,
i.e. one training run. Cells whose static fields agree form a *group* that runs as ONE compiled
program: their keys and hyper-parameters are stacked and `jax.vmap`ped (B = settings x seeds): a
`drivers.DeviceDriver` run through the same chunk loop as `oc-jax train` (`loop.drive`). Seed s gets
the key it gets in `oc-jax train --set seed=s`, so a cell can be rerun alone. By default cells that
differ only in `num_options` are packed into one group too (`pack`): the program is `max_options` wide (the
largest option count) and each cell's option count is traced (config.py, `max_options`); a cell's
metrics.jsonl is cut back to its own option count, so it has the fields of a plain run.

    SWEEP_DIR/sweep.yaml                 the resolved sweep: base config, grid, seeds
    SWEEP_DIR/cells.csv                  one line per cell: status, setting, seed, final return, timing
    SWEEP_DIR/curves.png                 5000-step binned mean +- 95 % bootstrap band per setting
    SWEEP_DIR/cells/<cell>/config.yaml   the cell's resolved config (seed=s, num_seeds=1)
    SWEEP_DIR/cells/<cell>/metrics.jsonl one row per update, as `oc-jax train` writes
    SWEEP_DIR/cells/<cell>/summary.json  status done | failed (+ error), final return, group timing

A cell whose losses or parameters go non-finite is marked failed and stops logging; the others
in its program finish. `resume` skips cells that have a summary (done or failed) and reruns the
rest from scratch (resumption is per whole cell: vmapped groups write no mid-run checkpoints).
Host-stepped envs (gym:, pyflyt:) cannot be vmapped; their cells run one after another as
`oc-jax train` runs (`runner.run`), and a cut-off host cell resumes from its own checkpoint.

Signals and --overwrite as for runs (oc_jax/run/loop.py): SIGINT/SIGTERM only set a flag, acted on
between programs, at chunk boundaries and at once during a compile. A replaced sweep folder is kept
aside until the first cell of the new sweep has finished; a sweep stopped or failed before that is
rolled back (no folder, or the old one renamed back).
"""

from __future__ import annotations

import concurrent.futures as futures
import csv
import io
import itertools
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from oc_jax.core.config import (
    FIELD_KINDS,
    HOST_FIELDS,
    Config,
    ConfigError,
    from_dict,
    load,
    parse_overrides,
    resolve_config,
    to_dict,
)
from oc_jax.envs.registry import is_host_env
from oc_jax.run.folders import SWEEP_FILE, claim_folder
from oc_jax.run.loop import Interrupted, StopSignal, wait_for
from oc_jax.run.metrics import read_metrics

SPEC_KEYS = ("config", "set", "options", "seeds", "grid")


class SweepError(ValueError):
    """Bad sweep spec or sweep folder (one line)."""


@dataclass(frozen=True)
class SweepSpec:
    base: dict[str, Any]  # resolved base config (to_dict)
    grid: dict[str, list[Any]]  # key -> values, in order (num_options first when given)
    seeds: list[int]


@dataclass(frozen=True)
class Cell:
    name: str
    setting: dict[str, Any]  # grid key -> value
    seed: int
    config: Config  # resolved: base + setting, seed=s, num_seeds=1


def _fmt(v: Any) -> str:
    s = repr(v) if isinstance(v, float) else str(v)
    return s.replace("/", "_").replace(" ", "")


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def setting_label(setting: dict[str, Any]) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in setting.items()) or "base"


def make_spec(spec_path: str | Path | None = None, config: str | None = None,
              overrides: dict[str, Any] | None = None, options: list[int] | None = None,
              seeds: int | list[int] | None = None,
              grid: dict[str, list[Any]] | None = None) -> SweepSpec:
    """Sweep spec from a YAML file and/or arguments (arguments win)."""
    d: dict[str, Any] = {}
    if spec_path is not None:
        p = resolve_config(spec_path, "sweeps", "sweep spec")  # a file, or a built-in spec's name
        try:
            d = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as e:
            raise SweepError(f"sweep spec '{spec_path}': not valid YAML ({str(e).splitlines()[0]})") \
                from None
        if not isinstance(d, dict):
            raise SweepError(f"sweep spec '{spec_path}': must be a mapping with keys {', '.join(SPEC_KEYS)}")
        unknown = sorted(set(d) - set(SPEC_KEYS))
        if unknown:
            raise SweepError(f"sweep spec key '{unknown[0]}': known keys are {', '.join(SPEC_KEYS)}")
    base_path = config if config is not None else d.get("config")
    if config is None and base_path is not None and (p.parent / str(base_path)).is_file():
        base_path = p.parent / str(base_path)  # a spec's `config:` is relative to the spec file
    sets = {**(d.get("set") or {}), **(overrides or {})}
    base = load(base_path, sets)
    g: dict[str, list[Any]] = {}
    opts = options if options is not None else d.get("options")
    if opts is not None:
        g["num_options"] = list(opts) if isinstance(opts, (list, tuple)) else [opts]
    for k, v in {**(d.get("grid") or {}), **(grid or {})}.items():
        g[k] = list(v) if isinstance(v, (list, tuple)) else [v]
    for k, vals in g.items():
        if k not in FIELD_KINDS:
            raise SweepError(f"grid key '{k}': not a config key (known: {', '.join(FIELD_KINDS)})")
        if k in HOST_FIELDS:
            raise SweepError(f"grid key '{k}': host keys cannot be swept (use 'seeds' for seeds)")
        try:  # coerce to the field's type as the config does (YAML reads 1e-4 as a string)
            vals = g[k] = [_plain(getattr(from_dict({**to_dict(base), k: v}), k)) for v in vals]
        except ConfigError as e:
            raise ConfigError(f"grid key '{k}': {e}") from None
        if not vals or len(set(map(repr, vals))) != len(vals):
            raise SweepError(f"grid key '{k}': needs a non-empty list of distinct values (got {vals})")
    s = seeds if seeds is not None else d.get("seeds", 1)
    if isinstance(s, bool) or not (isinstance(s, int) and s >= 1 or isinstance(s, list) and s and all(
            isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in s)):
        raise SweepError(f"sweep field 'seeds': must be a count >= 1 or a list of seeds >= 0 (got {s!r})")
    seed_list = list(range(base.seed, base.seed + s)) if isinstance(s, int) else list(s)
    if len(set(seed_list)) != len(seed_list):
        raise SweepError(f"sweep field 'seeds': seeds must be distinct (got {seed_list})")
    spec = SweepSpec(to_dict(base), g, seed_list)
    cells(spec)  # validates every cell's config
    return spec


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    """CLI `KEY=V1,V2,...` -> {key: [values]} (values read as YAML scalars)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise SweepError(f"grid '{item}': must be KEY=V1,V2,..., e.g. lr=1e-4,3e-4")
        k, v = item.split("=", 1)
        out[k.strip()] = [parse_overrides([f"x={x}"])["x"] for x in v.split(",") if x.strip()]
    return out


def cells(spec: SweepSpec) -> list[Cell]:
    """Every grid point x seed, in grid order, seeds innermost."""
    keys = list(spec.grid)
    out = []
    for values in itertools.product(*(spec.grid[k] for k in keys)):
        setting = dict(zip(keys, values))
        for seed in spec.seeds:
            try:
                cfg = from_dict({**spec.base, **setting, "seed": seed, "num_seeds": 1})
            except ConfigError as e:
                raise ConfigError(f"sweep cell {setting_label(setting)}: {e}") from None
            name = ",".join([f"{k}={_fmt(v)}" for k, v in setting.items()] + [f"seed={seed}"])
            out.append(Cell(name, setting, seed, cfg))
    return out


PACKED_KEYS = ("num_options", "max_options")  # static keys that may differ inside a packed program


def static_key(config: Config, pack: bool = True) -> str:
    """What must agree for cells to share one compiled program (everything but traced/host keys,
    and with `pack` the option count, which a padded program traces)."""
    d = {k: v for k, v in to_dict(config).items()
         if FIELD_KINDS[k] == "static" and not (pack and k in PACKED_KEYS)}
    return json.dumps(d, sort_keys=True)


def groups(cs: list[Cell], pack: bool = True) -> list[list[Cell]]:
    by: dict[str, list[Cell]] = {}
    for c in cs:
        by.setdefault(static_key(c.config, pack), []).append(c)
    return list(by.values())


def split_keys(spec: SweepSpec, pack: bool = True) -> list[str]:
    """The grid keys whose values need programs of their own (static keys, less the packed ones)."""
    return [k for k in spec.grid if FIELD_KINDS[k] == "static" and not (pack and k in PACKED_KEYS)]


def program_config(cs: list[Cell]) -> Config:
    """The config a group's program is built from: the first cell's, or, when the cells' option
    counts differ, one `max_options` wide (the largest count), each cell's count traced."""
    cfg = cs[0].config
    if all(c.config.num_options == cfg.num_options and c.config.max_options == cfg.max_options
           for c in cs):
        return cfg
    width = max(c.config.option_width for c in cs)
    return cfg.replace(num_options=width, max_options=width)


def parse_only(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise SweepError(f"--only '{item}': must be KEY=VALUE, e.g. num_options=2")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def select(cs: list[Cell], only: dict[str, str] | None) -> list[Cell]:
    """The cells matching every KEY=VALUE of `only` (all if empty); SweepError if none does."""
    chosen = [c for c in cs if _matches(c, only or {})]
    if not chosen:
        raise SweepError(f"--only {' '.join(f'{k}={v}' for k, v in (only or {}).items())}: matches no cell")
    return chosen


def _matches(cell: Cell, only: dict[str, str]) -> bool:
    vals = {**{k: _fmt(v) for k, v in cell.setting.items()}, "seed": str(cell.seed)}
    for k, v in only.items():
        if k not in vals:
            raise SweepError(f"--only key '{k}': not a grid key of this sweep (grid: "
                             f"{', '.join(list(vals))})")
        raw = parse_overrides([f"x={v}"])["x"]
        try:  # read the value as the config reads it (1e-3 -> 0.001)
            want = _fmt(_plain(getattr(cell.config.replace(**{k: raw}), k))) if k != "seed" else str(raw)
        except ConfigError:
            want = v
        if vals[k] != want:
            return False
    return True


# ------------------------------------------------------------------------------------------------
# sweep folder


def write_spec(spec: SweepSpec, out: Path) -> None:
    (out / SWEEP_FILE).write_text(yaml.safe_dump(
        {"base": spec.base, "grid": spec.grid, "seeds": spec.seeds}, sort_keys=False))


def open_spec_folder(spec: SweepSpec, out: Path, prog: str) -> None:
    """Create sweep folder `out` holding `spec`, or check that an existing one holds this very sweep
    (its resolved cells compared, so config keys added since then default); then it resumes.
    A different sweep there is a one-line SystemExit naming `prog`."""
    if (out / SWEEP_FILE).is_file():
        if [(c.name, c.config) for c in cells(read_spec(out))] != [(c.name, c.config) for c in cells(spec)]:
            raise SystemExit(f"{prog}: '{out}' holds a different sweep (other size or settings); "
                             "use another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    write_spec(spec, out)


def read_spec(sweep_dir: str | Path) -> SweepSpec:
    p = Path(sweep_dir) / SWEEP_FILE
    if not p.is_file():
        raise SweepError(f"'{sweep_dir}' is not a sweep folder (no {SWEEP_FILE})")
    try:
        d = yaml.safe_load(p.read_text())
        spec = SweepSpec(d["base"], d["grid"], d["seeds"])
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as e:
        raise SweepError(f"'{p}': not a readable sweep spec ({type(e).__name__}: "
                         f"{(str(e).splitlines() or [''])[0][:120]}); keys base, grid, seeds") from None
    cells(spec)
    return spec


def cell_dir(sweep_dir: Path, cell: Cell) -> Path:
    return Path(sweep_dir) / "cells" / cell.name


def cell_status(sweep_dir: Path, cell: Cell) -> str:
    """'done', 'failed' (finished) or 'pending' (not run, or cut off mid-run)."""
    p = cell_dir(sweep_dir, cell) / "summary.json"
    if not p.is_file():
        return "pending"
    try:
        return json.loads(p.read_text()).get("status", "done")
    except json.JSONDecodeError:
        return "pending"


def _start_cell(sweep_dir: Path, cell: Cell) -> Path:
    d = cell_dir(sweep_dir, cell)
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(yaml.safe_dump(to_dict(cell.config), sort_keys=False))
    return d


def _write_summary(d: Path, summary: dict[str, Any]) -> None:
    tmp = d / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, d / "summary.json")


def write_table(sweep_dir: Path, spec: SweepSpec) -> Path:
    """cells.csv from the cell folders (atomic, so parallel sweep processes never tear it)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    keys = list(spec.grid)
    w.writerow(["cell", "status", *keys, "seed", "final_return", "env_steps", "compile_seconds",
                "train_seconds", "group_size", "steps_per_second", "error"])
    for c in cells(spec):
        p = cell_dir(sweep_dir, c) / "summary.json"
        s = json.loads(p.read_text()) if p.is_file() else {}
        fr = (s.get("final_return") or {}).get(str(c.seed))
        w.writerow([c.name, cell_status(sweep_dir, c), *[c.setting[k] for k in keys], c.seed,
                    "" if fr is None else fr, s.get("env_steps_per_seed", ""),
                    s.get("compile_seconds", ""), s.get("train_seconds", ""), s.get("group_size", ""),
                    s.get("steps_per_second", ""), s.get("error", "")])
    tmp = Path(sweep_dir) / f"cells.csv.{os.getpid()}.tmp"
    tmp.write_text(buf.getvalue())
    os.replace(tmp, Path(sweep_dir) / "cells.csv")
    return Path(sweep_dir) / "cells.csv"


def curves(sweep_dir: str | Path, by: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Finished cells' metric rows grouped by setting (all grid keys, or those in `by`), seeds merged."""
    spec = read_spec(sweep_dir)
    out: dict[str, list[dict[str, Any]]] = {}
    for c in cells(spec):
        if cell_status(Path(sweep_dir), c) != "done":
            continue
        setting = {k: v for k, v in c.setting.items() if by is None or k in by}
        out.setdefault(setting_label(setting), []).extend(read_metrics(cell_dir(Path(sweep_dir), c)))
    return out


# ------------------------------------------------------------------------------------------------
# running


def _batch(cs: list[Cell]):
    import jax
    import jax.numpy as jnp

    from oc_jax.core.train import seed_keys

    keys = jnp.concatenate([seed_keys(c.seed, 1) for c in cs])
    hp = jax.tree.map(lambda *xs: jnp.stack(xs), *[c.config.hparams() for c in cs])
    return keys, hp


def _driver(cs: list[Cell]):
    """One group's device driver: the cells' keys and hyper-parameters stacked (B = len(cs))."""
    from oc_jax.run.drivers import DeviceDriver

    keys, hp = _batch(cs)  # hp.num_active_options: each cell's own option count
    driver = DeviceDriver(program_config(cs), keys, hp, hp_batched=True, seeds=list(range(len(cs))))
    ks = sorted({c.config.num_options for c in cs})
    driver.desc = f"{cs[0].config.env} {'/'.join(map(str, ks))}opt x{len(cs)}"
    return driver


def _run_group(sweep_dir: Path, cs: list[Cell], driver, progress: bool, stop: StopSignal) -> int | None:
    """Train one group (one program, cells vmapped); returns the signal number if interrupted."""
    import jax

    from oc_jax.core.analysis import cut_options
    from oc_jax.run.loop import drive, nonfinite_seeds
    from oc_jax.run.metrics import final_returns, metric_rows

    cfg = program_config(cs)
    state = wait_for(driver.start, stop, "before the group's first chunk")
    dirs = [_start_cell(sweep_dir, c) for c in cs]
    files = [open(d / "metrics.jsonl", "w") for d in dirs]
    live = np.ones(len(cs), dtype=bool)
    steps_per_chunk = driver.steps_per_chunk
    timing = {"compile_seconds": round(driver.compile_seconds, 2), "group_size": len(cs),
              "device": str(jax.devices()[0])}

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
                _write_summary(dirs[i], {**base_summary(cs[i]), "status": "failed",
                                         "error": f"non-finite {first_bad[i]} in the updates up to env "
                                                  f"step {done * steps_per_chunk}",
                                         "env_steps_per_seed": done * steps_per_chunk})
                continue
            mine = {k: np.asarray(v)[i:i + 1] for k, v in metrics.items()}  # [1, iters, ...]
            if cs[i].config.option_width != cfg.option_width:  # packed: [O] metrics cut to this k
                mine = cut_options(mine, cs[i].config.option_width, axis=2)
            for r in metric_rows(mine, [cs[i].seed]):
                files[i].write(json.dumps(r) + "\n")
            files[i].flush()
        return live

    try:
        loop = drive(driver, state, stop, on_chunk=on_chunk, progress=progress)
    finally:
        for f in files:
            f.close()
    if loop.interrupted is not None:
        return loop.interrupted
    steps = loop.done * steps_per_chunk
    for i in np.nonzero(live)[0]:
        rows = read_metrics(dirs[i])
        _write_summary(dirs[i], {
            **base_summary(cs[i]), "status": "done", "env_steps_per_seed": steps,
            "final_return": {str(k): v for k, v in final_returns(rows, [cs[i].seed]).items()},
            "train_seconds": round(loop.train_seconds, 2),
            "steps_per_second": round(len(cs) * steps / max(loop.train_seconds, 1e-9), 1)})
    return None


def _run_host_cell(sweep_dir: Path, c: Cell, progress: bool) -> int | None:
    """One host-env cell as `oc-jax train` runs it; a cut-off cell with a checkpoint resumes from it
    (host runs checkpoint like device runs). Returns the signal number if interrupted."""
    from oc_jax.run import checkpoint
    from oc_jax.run.loop import Finished, NumericalError
    from oc_jax.run.runner import run

    d = cell_dir(sweep_dir, c)
    resume = (d / "config.yaml").is_file() and checkpoint.latest(d) is not None
    try:
        try:
            if not resume and d.exists():
                shutil.rmtree(d)  # this sweep's own cut-off cell: rerun from scratch
            s = run(c.config, d, progress=progress, resume=resume)
        except Finished:  # trained to the end, stopped before its summary: rerun from scratch
            shutil.rmtree(d)
            s = run(c.config, d, progress=progress)
    except NumericalError as e:
        d.mkdir(parents=True, exist_ok=True)
        _write_summary(d, {"env": c.config.env, "num_options": c.config.num_options,
                           "setting": c.setting, "seeds": [c.seed], "status": "failed",
                           "error": str(e)})
        return None
    if "interrupted" in s:
        return int(s["interrupted"])
    s = {k: v for k, v in s.items() if k != "out_dir"}
    _write_summary(d, {**s, "setting": c.setting, "status": "done", "group_size": 1,
                       "final_return": {str(k): v for k, v in s["final_return"].items()}})
    return None


def default_compile_workers(n_groups: int) -> int:
    """Compile the next programs while one trains on an accelerator; on a CPU, one thing at a time."""
    import jax

    if jax.default_backend() == "cpu":
        return 0
    return max(1, min(n_groups, 4, (os.cpu_count() or 2) // 2))


def run_sweep(spec: SweepSpec | None, out_dir: str | Path, *, resume: bool = False,
              overwrite: bool = False, only: dict[str, str] | None = None, progress: bool = True,
              compile_workers: int | None = None, pack: bool = True) -> dict[str, Any]:
    """Run every pending cell of the sweep (those matching `only`); returns counts and the folder.
    `pack` (default) runs cells that differ only in num_options as one padded program.

    Fresh (`resume=False`): creates `out_dir` (refusing a non-empty one unless `overwrite` and it is
    an oc-jax run or sweep folder) and writes sweep.yaml. `resume=True`: reads `out_dir`/sweep.yaml
    and skips finished cells. A signal before the first cell finished raises `loop.Interrupted`
    (a fresh sweep's folder rolled back); after it, the summary's "interrupted" names the signal."""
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
        claim = None
        if not resume:
            claim = claim_folder(out, overwrite, what="sweep folder")
        try:
            if claim is not None:
                write_spec(spec, out)
            return _run_cells(spec, out, every, chosen, claim, stop, progress, compile_workers,
                              pack)
        except BaseException:
            if claim is not None:
                claim.rollback()  # no-op once a cell has finished (committed)
            raise


def _run_cells(spec: SweepSpec, out: Path, every: list[Cell], chosen: list[Cell], claim, stop: StopSignal,
               progress: bool, compile_workers: int | None, pack: bool) -> dict[str, Any]:
    pending = [c for c in chosen if cell_status(out, c) == "pending"]
    todo = groups(pending, pack)
    device = [g for g in todo if not is_host_env(g[0].config.env)]
    host = [g for g in todo if is_host_env(g[0].config.env)]
    workers = default_compile_workers(len(device)) if compile_workers is None else compile_workers
    t0 = time.perf_counter()
    interrupted = None
    pool = futures.ThreadPoolExecutor(workers) if workers > 0 and device else None
    drivers = [_driver(g) for g in device]

    def finished_one() -> None:
        write_table(out, spec)
        if claim is not None:
            claim.commit()  # a cell of the new sweep is finished: a replaced folder goes now

    try:
        jobs = [pool.submit(d.compile) for d in drivers] if pool else [None] * len(device)
        for g, driver, job in zip(device, drivers, jobs):
            what = f"while compiling the program of {g[0].name} and {len(g) - 1} more cell(s)"
            wait_for(job.result if job is not None else driver.compile, stop, what)
            interrupted = _run_group(out, g, driver, progress, stop)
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
    write_table(out, spec)
    status = [cell_status(out, c) for c in every]
    summary = {"out_dir": str(out), "cells": len(every), "ran": len(pending),
               "skipped": len(chosen) - len(pending), "done": status.count("done"),
               "failed": status.count("failed"), "pending": status.count("pending"),
               "wall_seconds": round(time.perf_counter() - t0, 1), "interrupted": interrupted}
    if status.count("done"):
        plot_sweep(out)
    return summary


def plot_sweep(sweep_dir: str | Path, path: str | Path | None = None) -> Path:
    from oc_jax.report.plots import plot_curves

    spec = read_spec(sweep_dir)
    path = Path(path) if path is not None else Path(sweep_dir) / "curves.png"
    env = spec.base["env"]
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp{path.suffix}")  # parallel sweeps: atomic
    plot_curves(curves(sweep_dir), tmp, f"{env}: mean and 95% bootstrap CI over seeds",
                total_steps=spec.base["total_steps"])
    os.replace(tmp, path)
    return path

