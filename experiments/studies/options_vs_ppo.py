"""Options against PPO: our PPO and the recommended option agent (1, 2, 4 options) on MJX tasks.

Per task, two sweeps (oc_jax/run/sweep.py), each resumable and written cell by cell:

    OUT/<task>/ppo/   configs/ppo_<task>.yaml, `seeds` seeds (one program)
    OUT/<task>/oc/    the option config (configs/oc_<task>.yaml if present, else
                      configs/oc_mujoco.yaml with env=<task>), num_options 1, 2, 4 (`--options`)
                      x `seeds` seeds (one program per option count, or one for all where the
                      sweep packs them)
    OUT/<task>/remedy/  with `--remedy KEY=VALUE ...`: the option config plus those keys (a collapse
                      remedy, docs/options.md), 2 options, `seeds` seeds; reported as "OC 2 + remedy"
    OUT/<task>/paper/   with `--agents ... paper`: the paper's agent, configs/<task>.yaml as it is
                      (epsilon-greedy over Q_Omega, horizon 5000, no normalisers), 2 options, `seeds`
                      seeds; reported as "paper OC 2". It keeps its horizon and minibatch size, so
                      its num_envs is the largest divisor of its horizon <= num_envs (5000: 8 -> 8,
                      128 -> 125)

`--agents` picks which of ppo, oc, paper, remedy run (default: ppo oc, and remedy with `--remedy`).

Both get the same total_steps and num_envs (horizon = num_envs x rollout length stays the configs'
2048), and the option agent takes the task-specific keys of the PPO config (`TASK_KEYS`: the env,
e.g. Hopper-v5, its physics engine, episode length and initial action std). As soon
as a task's sweeps are done, OUT/<task>/result.json is written and the report
(OUT/options_vs_ppo.{md,json,png}) is redrawn from every finished task, so a cut-off run keeps what
it measured; rerunning the same command resumes (finished cells are skipped).

Report, per task and agent (final return = a seed's mean 5000-step-binned return over the last 10 %
of training, as in oc_jax.report.stats):
* final IQM and mean with 95 % percentile-bootstrap CIs over seeds (`stats.summarize`);
* probability of improvement over PPO, P(X > Y) = mean over seed pairs (x_i, y_j) of
  [x_i > y_j] + 0.5 [x_i = y_j] (rliable's definition for one task), with a 95 % CI from a
  bootstrap that resamples each agent's seeds independently;
* option statistics over the last 10 % of updates: usage per option (sorted per seed, largest
  first, so "option 1" is each seed's most used one), mean option duration, switch rate, the
  share of updates flagged as collapsed (analysis.option_collapse), and the seeds whose options
  stay distinct (>= 2 options each on > 10 % of the steps and mean duration > 5 steps);
* the mean curve with its 95 % bootstrap band (figure).

    python -m experiments.studies.options_vs_ppo run --out experiments/results/options_vs_ppo      # GPU size
    python -m experiments.studies.options_vs_ppo run --small --tasks inverted_pendulum --out /tmp/ovp
    python -m experiments.studies.options_vs_ppo run --gpus 4 --out DIR       # one task per GPU at a time
    python -m experiments.studies.options_vs_ppo report --out DIR                                    # redraw
"""

from __future__ import annotations

import argparse
import concurrent.futures as futures
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from oc_jax.report import stats
from oc_jax.report import sweeps as sweep_report
from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]

TASKS = ("walker2d", "hopper", "halfcheetah", "ant", "inverted_pendulum")
OPTION_COUNTS = (1, 2, 4)
AGENTS = ("ppo", "oc", "paper", "remedy")
FINAL_FRACTION = 0.1
DISTINCT_USAGE = 0.10  # an option counts as used above this share of the steps
DISTINCT_DURATION = 5.0  # and the options' mean duration must exceed this many steps
# taken from the task's PPO config by the option agent (the env: Hopper-v5, not the brax port hopper)
TASK_KEYS = ("env", "physics", "episode_length", "init_log_std")
SIZES = {  # total_steps, seeds, num_envs
    "full": (1_000_000, 16, 128),
    "small": (8192, 2, 8),
}


# ------------------------------------------------------------------------------------------------
# statistics (pure numpy; tested against direct numpy references in tests/test_options_vs_ppo.py)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) over all seed pairs: mean of [x_i > y_j] + 0.5 [x_i == y_j]  (rliable, one task)."""
    x, y = np.asarray(x, float)[:, None], np.asarray(y, float)[None, :]
    return float(np.mean((x > y) + 0.5 * (x == y)))


def poi_ci(x: np.ndarray, y: np.ndarray, confidence: float = 0.95, n_resamples: int = 2000,
           seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap CI of P(X > Y), resampling X's and Y's seeds independently."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2 or len(y) < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    xi = rng.integers(0, len(x), (n_resamples, len(x)))
    yi = rng.integers(0, len(y), (n_resamples, len(y)))
    xs, ys = x[xi][:, :, None], y[yi][:, None, :]
    p = np.mean((xs > ys) + 0.5 * (xs == ys), axis=(1, 2))
    a = (1.0 - confidence) / 2
    return float(np.quantile(p, a)), float(np.quantile(p, 1 - a))


def _seed_rows(rows: list[dict[str, Any]]) -> dict[int, list[dict[str, Any]]]:
    out: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(int(r["seed"]), []).append(r)
    return {s: sorted(v, key=lambda r: r["env_steps"]) for s, v in sorted(out.items())}


def _nanmean(values: list[Any]) -> float:
    a = np.array([np.nan if v is None else v for v in values], dtype=float)
    return float(np.nanmean(a)) if np.isfinite(a).any() else math.nan


def option_summary(rows: list[dict[str, Any]], fraction: float = FINAL_FRACTION) -> dict[str, Any]:
    """Option statistics of one agent's seeds over the last `fraction` of each seed's updates."""
    usage, duration, switch, collapse, distinct = [], [], [], [], []
    for rs in _seed_rows(rows).values():
        tail = rs[-max(1, int(round(fraction * len(rs)))):]
        u = np.array([[np.nan if v is None else v for v in r["option_usage"]] for r in tail], float)
        u = np.sort(np.nanmean(u, axis=0))[::-1]  # per seed, most used option first
        d = _nanmean([r.get("option_duration") for r in tail])
        usage.append(u)
        duration.append(d)
        switch.append(_nanmean([r.get("switch_rate") for r in tail]))
        collapse.append(_nanmean([r.get("option_collapse") for r in tail]))
        distinct.append(bool(np.sum(u > DISTINCT_USAGE) >= 2 and d > DISTINCT_DURATION))
    if not usage:
        return {}
    return {"usage": [float(v) for v in np.mean(np.stack(usage), axis=0)],
            "duration": _nanmean(duration), "switch_rate": _nanmean(switch),
            "collapse": _nanmean(collapse), "distinct_seeds": int(sum(distinct)),
            "seeds": len(usage)}


def agent_result(rows: list[dict[str, Any]], total_steps: int, ppo_final: np.ndarray | None,
                 n_resamples: int = stats.N_RESAMPLES) -> dict[str, Any]:
    """Final returns, their summary, P(> PPO) with its CI and option statistics of one agent."""
    edges, by_seed = stats.binned_seeds(rows, total_steps)
    seeds = sorted(by_seed)
    curves = np.stack([by_seed[s] for s in seeds])
    final = stats.final_returns(curves, FINAL_FRACTION)
    out: dict[str, Any] = {"seeds": seeds, "final": [float(v) for v in final],
                           **stats.summarize(final, n_resamples=n_resamples),
                           "options": option_summary(rows)}
    if ppo_final is not None:
        out["poi"] = probability_of_improvement(final, ppo_final)
        out["poi_lo"], out["poi_hi"] = poi_ci(final, ppo_final, n_resamples=n_resamples)
    mean, lo, hi = stats.mean_ci(curves, n_resamples=n_resamples)
    out["curve"] = {"edges": [int(e) for e in edges], "mean": _list(mean), "lo": _list(lo),
                    "hi": _list(hi)}
    return out


def _write(path: Path, text: str) -> None:
    """Atomic write (tasks running in parallel processes redraw the same report)."""
    folders.write_text(path, text)


def _list(a: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(a, float)]


# ------------------------------------------------------------------------------------------------
# the runs


def option_config(task: str) -> Path:
    own = ROOT / "configs" / f"oc_{task}.yaml"
    return own if own.is_file() else ROOT / "configs" / "oc_mujoco.yaml"


def task_specs(task: str, steps: int, seeds: int, num_envs: int,
               extra: dict[str, Any] | None = None, options: list[int] | None = None,
               remedy: dict[str, Any] | None = None,
               agents: tuple[str, ...] | None = None, diagnostics: bool = False) -> dict[str, Any]:
    """{'ppo': SweepSpec[, 'oc', 'paper', 'remedy': SweepSpec]} of one task (`agents`; default ppo,
    oc and remedy where `remedy` is given; `diagnostics`: the option agents log diag/*; SystemExit
    naming a missing config)."""
    from oc_jax.run import sweep_spec

    ppo_cfg = ROOT / "configs" / f"ppo_{task}.yaml"
    for p in (ppo_cfg, option_config(task)):
        if not p.is_file():
            raise SystemExit(f"options_vs_ppo: task '{task}': config {p.relative_to(ROOT)} not found")
    from oc_jax.core.config import load

    size = {"total_steps": steps, "num_envs": num_envs, **(extra or {})}
    ppo = sweep_spec.make_spec(config=str(ppo_cfg), overrides=size, seeds=seeds)
    task_keys = {k: getattr(load(str(ppo_cfg)), k) for k in TASK_KEYS}
    if diagnostics:
        task_keys["diagnostics"] = True
    agents = agents or (("ppo", "oc", "remedy") if remedy else ("ppo", "oc"))
    out = {"ppo": ppo} if "ppo" in agents else {}
    if "oc" in agents:
        out["oc"] = sweep_spec.make_spec(config=str(option_config(task)), overrides={**task_keys, **size},
                                         options=list(options or OPTION_COUNTS), seeds=seeds)
    if "paper" in agents:
        paper_cfg = ROOT / "configs" / f"{task}.yaml"
        if not paper_cfg.is_file():
            raise SystemExit(f"options_vs_ppo: task '{task}': config {paper_cfg.relative_to(ROOT)} "
                             "not found")
        horizon = load(str(paper_cfg)).horizon
        paper = {**size, "num_envs": paper_envs(horizon, size["num_envs"]), "num_options": 2,
                 "diagnostics": diagnostics}
        out["paper"] = sweep_spec.make_spec(config=str(paper_cfg), overrides=paper, seeds=seeds)
    if "remedy" in agents:
        if not remedy:
            raise SystemExit("options_vs_ppo: --agents remedy needs --remedy KEY=VALUE ...")
        out["remedy"] = sweep_spec.make_spec(config=str(option_config(task)),
                                             overrides={**task_keys, **size, **remedy},
                                             options=[2], seeds=seeds)
    return out


def paper_envs(horizon: int, num_envs: int) -> int:
    """The largest divisor of the paper agent's horizon that is <= num_envs (its layout keeps the
    horizon T and the minibatch size; 5000 -> 8 at 8 envs, 125 at 128)."""
    return max(d for d in range(1, max(1, min(num_envs, horizon)) + 1) if horizon % d == 0)


def _prepare(spec, out: Path) -> None:
    """Create the sweep folder, or check that an existing one holds this very sweep."""
    from oc_jax.run import sweep_folder

    sweep_folder.open_spec_folder(spec, out, "options_vs_ppo")


def task_groups(task_dir: Path) -> dict[str, list[dict[str, Any]]]:
    """{'PPO': rows, 'OC 1': rows, 'OC 2': rows, 'OC 4': rows} of a task's finished cells."""

    out: dict[str, list[dict[str, Any]]] = {}
    if (task_dir / "ppo" / folders.SWEEP_FILE).is_file():
        rows = [r for v in sweep_report.curves(task_dir / "ppo").values() for r in v]
        if rows:
            out["PPO"] = rows
    if (task_dir / "oc" / folders.SWEEP_FILE).is_file():
        for label, rows in sweep_report.curves(task_dir / "oc", by=["num_options"]).items():
            out[f"OC {label.split('=')[1]}"] = rows
    for kind, label in (("remedy", "OC 2 + remedy"), ("paper", "paper OC 2")):
        if (task_dir / kind / folders.SWEEP_FILE).is_file():
            rows = [r for v in sweep_report.curves(task_dir / kind).values() for r in v]
            if rows:
                out[label] = rows
    return out


def task_result(task_dir: Path, n_resamples: int = stats.N_RESAMPLES) -> dict[str, Any]:
    groups = task_groups(task_dir)
    if "PPO" not in groups:
        return {}
    total = max(int(r["env_steps"]) for v in groups.values() for r in v)
    ppo = agent_result(groups["PPO"], total, None, n_resamples)
    res = {"total_steps": total, "agents": {"PPO": ppo}}
    for label in sorted(k for k in groups if k != "PPO"):
        res["agents"][label] = agent_result(groups[label], total, np.array(ppo["final"]), n_resamples)
    return res


def _run_parallel(tasks: list[str], out: Path, gpus: int, argv_rest: list[str]) -> int:
    """One subprocess per task, `gpus` at a time, each pinned to one GPU (CUDA_VISIBLE_DEVICES)."""
    free: list[int] = list(range(gpus))
    import threading

    lock = threading.Lock()

    def one(task: str) -> int:
        with lock:
            gpu = free.pop(0)
        try:
            cmd = [sys.executable, "-m", "experiments.studies.options_vs_ppo", "run", "--out", str(out),
                   "--tasks", task, *argv_rest]
            env = {**os.environ, "CUDA_VISIBLE_DEVICES": str(gpu)}
            return subprocess.run(cmd, env=env, cwd=ROOT).returncode
        finally:
            with lock:
                free.append(gpu)

    with futures.ThreadPoolExecutor(gpus) as pool:
        rcs = list(pool.map(one, tasks))
    report(out)
    bad = [t for t, rc in zip(tasks, rcs) if rc]
    if bad:
        print(f"options_vs_ppo: task(s) {', '.join(bad)} did not finish; rerun to resume", file=sys.stderr)
    return 1 if bad else 0


def run(tasks: list[str], out: Path, steps: int, seeds: int, num_envs: int,
        extra: dict[str, Any], progress: bool, gpus: int = 1, argv_rest: list[str] | None = None,
        pack: bool = True, options: list[int] | None = None,
        remedy: dict[str, Any] | None = None, agents: tuple[str, ...] | None = None,
        diagnostics: bool = False) -> int:
    from oc_jax.run import sweep as sw

    specs = {t: task_specs(t, steps, seeds, num_envs, extra, options, remedy, agents, diagnostics)
             for t in tasks}  # all checked first
    out.mkdir(parents=True, exist_ok=True)
    if gpus > 1 and len(tasks) > 1:
        return _run_parallel(tasks, out, gpus, argv_rest)
    timing_path = out / f"timing_{'_'.join(tasks)}.json" if len(tasks) == 1 else out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    for t in tasks:
        for kind in specs[t]:
            d = out / t / kind
            _prepare(specs[t][kind], d)
            t0 = time.perf_counter()
            s = sw.run_sweep(None, d, resume=True, progress=progress, pack=pack)
            timing[f"{t}/{kind}"] = {"wall_seconds": round(time.perf_counter() - t0, 1),
                                     "ran_cells": s["ran"], "done": s["done"], "failed": s["failed"]}
            _write(timing_path, json.dumps(timing, indent=1) + "\n")
            if s["interrupted"] is not None:
                print(f"options_vs_ppo: interrupted; rerun the same command to resume {out}",
                      file=sys.stderr)
                return 128 + s["interrupted"]
        _write(out / t / "result.json", json.dumps(task_result(out / t), indent=1) + "\n")
        report(out)
        print(f"options_vs_ppo: {t} done ({out / t / 'result.json'})", flush=True)
    return 0


# ------------------------------------------------------------------------------------------------
# the report


def _fmt_ci(r: dict[str, Any], k: str, digits: int = 0) -> str:
    v, lo, hi = r.get(k), r.get(f"{k}_lo"), r.get(f"{k}_hi")
    if v is None or not np.isfinite(v):
        return "–"
    ci = "" if lo is None or not np.isfinite(lo) else f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return f"{v:.{digits}f}{ci}"


def report(out: Path) -> dict[str, Any]:
    """Table (md), data (json) and figure (png) over every task with a result.json in `out`."""
    results = {t: json.loads((out / t / "result.json").read_text())
               for t in TASKS if (out / t / "result.json").is_file()}
    results = {t: r for t, r in results.items() if r}
    lines = ["| task | agent | seeds | final IQM [95 % CI] | final mean [95 % CI] | IQM / PPO | "
             "P(> PPO) [95 % CI] | usage per option | mean duration | switch rate | "
             "collapsed updates | distinct seeds |", "|" + "---|" * 12]
    for t, res in results.items():
        ppo_iqm = res["agents"]["PPO"]["iqm"]
        for label, r in res["agents"].items():
            o = r.get("options") or {}
            multi = label not in ("PPO", "OC 1")
            usage = " / ".join(f"{u:.2f}" for u in o.get("usage", [])) if multi else "–"
            ratio = "–" if label == "PPO" or not ppo_iqm else f"{r['iqm'] / ppo_iqm:.2f}"
            poi = _fmt_ci(r, "poi", 2) if "poi" in r else "–"
            dist = f"{o.get('distinct_seeds', 0)}/{o.get('seeds', 0)}" if multi else "–"
            lines.append(
                f"| {t} | {label} | {len(r['seeds'])} | {_fmt_ci(r, 'iqm')} | {_fmt_ci(r, 'mean')} | "
                f"{ratio} | {poi} | {usage} | {o.get('duration', math.nan):.1f} | "
                f"{o.get('switch_rate', math.nan):.3f} | {o.get('collapse', math.nan):.2f} | {dist} |")
    md = "\n".join(lines) + "\n"
    _write(out / "options_vs_ppo.md", md)
    _write(out / "options_vs_ppo.json", json.dumps(results, indent=1) + "\n")
    if results:
        _figure(results, out / "options_vs_ppo.png")  # atomic (folders.save_figure)
    return results


def _figure(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
    colors = {"PPO": "k", "OC 1": "tab:blue", "OC 2": "tab:orange", "OC 4": "tab:green",
              "OC 2 + remedy": "tab:red", "paper OC 2": "tab:purple"}
    for ax, (t, res) in zip(axes[0], results.items()):
        for label, r in res["agents"].items():
            c = r["curve"]
            x = np.array(c["edges"])
            f = lambda k: np.array([np.nan if v is None else v for v in c[k]], float)  # noqa: E731
            ax.plot(x, f("mean"), color=colors.get(label), lw=1.6, label=f"{label} (n={len(r['seeds'])})")
            ax.fill_between(x, f("lo"), f("hi"), color=colors.get(label), alpha=0.18, lw=0)
        ax.set_title(t, fontsize=10)
        ax.set_xlabel("env steps (per seed)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("episode return")
    axes[0][0].legend(fontsize=7)
    fig.text(0.995, 0.005, "5000-step bins; band: 95 % bootstrap CI of the mean over seeds",
             ha="right", va="bottom", fontsize=7, alpha=0.7)
    fig.tight_layout()
    folders.save_figure(fig, path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train (or resume) every task, then report")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    r.add_argument("--small", action="store_true", help=f"CPU smoke size {SIZES['small']} "
                   "(total_steps, seeds, num_envs)")
    r.add_argument("--steps", type=int, help="total_steps per seed (default 1M)")
    r.add_argument("--seeds", type=int, help="seeds per agent (default 16)")
    r.add_argument("--num-envs", type=int, help="envs per seed (default 128: horizon 2048 = 128 x 16)")
    r.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="extra overrides for every run")
    r.add_argument("--gpus", type=int, default=1,
                   help="run tasks in parallel, one process per task on each of this many GPUs")
    r.add_argument("--no-pack", action="store_true",
                   help="one program per option count instead of one padded program for 1, 2 and 4 "
                        "options (smaller programs: each finishes, and is kept, on its own)")
    r.add_argument("--options", type=int, nargs="+", help="option counts of the option agent "
                   f"(default {' '.join(map(str, OPTION_COUNTS))})")
    r.add_argument("--remedy", nargs="+", default=[], metavar="KEY=VALUE",
                   help="also run the option agent with these keys (2 options), as 'OC 2 + remedy'")
    r.add_argument("--agents", nargs="+", choices=AGENTS, help="which agents run (default: ppo oc, "
                   "and remedy with --remedy); paper: configs/<task>.yaml, 2 options")
    r.add_argument("--diagnostics", action="store_true",
                   help="the option agents log the collapse diagnostics (diag/*) every update")
    r.add_argument("--no-progress", action="store_true")
    q = sub.add_parser("report", help="redraw the table and figure from finished tasks")
    q.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    if a.cmd == "report":
        for t in TASKS:  # recomputed from the cells where they are here; a result.json kept alone
            # (the cells of a finished task need not be kept) is left as it is
            if (a.out / t / "ppo" / "cells").is_dir():
                _write(a.out / t / "result.json", json.dumps(task_result(a.out / t), indent=1) + "\n")
        report(a.out)
        print((a.out / "options_vs_ppo.md").read_text())
        return 0
    from oc_jax.core.config import parse_overrides

    steps, seeds, num_envs = SIZES["small" if a.small else "full"]
    steps, seeds, num_envs = a.steps or steps, a.seeds or seeds, a.num_envs or num_envs
    rest = ["--steps", str(steps), "--seeds", str(seeds), "--num-envs", str(num_envs), "--no-progress",
            *(["--set", *a.set] if a.set else [])]
    if a.no_pack:
        rest.append("--no-pack")
    if a.options:
        rest += ["--options", *map(str, a.options)]
    if a.remedy:
        rest += ["--remedy", *a.remedy]
    if a.agents:
        rest += ["--agents", *a.agents]
    if a.diagnostics:
        rest.append("--diagnostics")
    agents = tuple(a.agents) if a.agents else None  # without ppo: the task's PPO sweep runs elsewhere
    return run(a.tasks, a.out, steps, seeds, num_envs, parse_overrides(a.set), not a.no_progress,
               a.gpus, rest, pack=not a.no_pack, options=a.options, remedy=parse_overrides(a.remedy),
               agents=agents, diagnostics=a.diagnostics)


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "options_vs_ppo"))
