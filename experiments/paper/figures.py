"""Reproduce the paper's Figure 1 (Option-Critic with intra-option PPO, 1/2/4 options) and Figure 2
(PPO: ours beside Stable-Baselines3) as PNG + PDF + CSV, with honest across-seed statistics.

    python -m experiments.paper.figures figure1 [--small] [--out DIR] [--tasks T ...] [--seeds N] [--gpus N]
    python -m experiments.paper.figures figure2 [--small] [--out DIR] [--tasks T ...] [--no-sb3] [--no-ours]
    python -m experiments.paper.figures figure1 --draw-only --out DIR        # redraw from what finished

Each task's runs are one `oc-jax sweep` folder (configs/sweeps/figure*_<task>[_small].yaml), so a
rerun with the same --out resumes: finished cells are skipped. Curves are binned over 5000 env steps
(the paper's smoothing), drawn as the mean over seeds with a 95 % percentile-bootstrap band; the
final-return table (mean and IQM over seeds, each with a 95 % bootstrap CI) uses each seed's mean
binned return over the last 10 % of training. A task with no finished run is drawn as a marked
empty panel saying how to produce it. The MuJoCo panels run Gymnasium's InvertedPendulum-v5 and
Walker2d-v5 (configs/inverted_pendulum.yaml, walker2d.yaml, ppo_*.yaml: `physics: auto`, MuJoCo's C
engine on a CPU and MJX on a GPU), the same tasks SB3 runs through gymnasium. QuadX-Waypoints runs
on the JAX twin of PyFlyt's env (`quadx_waypoints`, oc_jax/envs/quadx.py, docs/quadx.md), vmapped
like the MuJoCo tasks; single-seed host PyFlyt runs given with --runs quadx_waypoints=DIR are drawn
beside the twin's curves, labelled "(PyFlyt)".

--small: the whole figure on a 2-core CPU in <= 30 min: fewer seeds, fewer steps (stamped on the
figure); on a CPU its tasks run side by side, one `oc-jax sweep` process each, one per core
(--task-jobs K sets how many; one task's program leaves part of the cores idle). Default: the full
figure for a GPU, 16 seeds per curve, the paper's step budgets.
--gpus N runs one sweep group (task x option count) per GPU, N at a time, in subprocesses;
--jobs-per-gpu K lets K groups share each GPU (1/K of its memory each), so one group's compilation
overlaps another's training. --runs TASK=RUN_DIR ... draws TASK's panel (Figure 1: by option
count; Figure 2: our PPO) from plain `oc-jax train` folders (e.g. the 1.5M-step QuadX runs, trained
one seed at a time).

Outputs in OUT (default experiments/results/figures[_small]):
    figureK.png / .pdf           the figure
    figureK_curves.csv           task, curve, env_steps (bin right edge), mean, ci_low, ci_high, n_seeds
    figureK_seeds.csv            task, curve, seed, env_steps, binned return (the data under the curves)
    figureK_final.csv / .md      task, curve, n, mean [95 % CI], IQM [95 % CI]
    figureK_timing.json          per task: wall time of this call, per-program compile / train seconds
    figureK/<task>/              the sweep folders (cells with config.yaml, metrics.jsonl, summary.json)
    figure2/sb3/<task>/seed=S/   SB3 runs, same files
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import queue
import subprocess
import sys
import textwrap
import time
from concurrent import futures
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oc_jax.core.config import ConfigError, parse_overrides
from oc_jax.report import stats
from oc_jax.report import sweeps as sweep_report
from oc_jax.run import folders, sweep_folder, sweep_spec
from oc_jax.run import sweep as sw
from oc_jax.run.metrics import has_metrics

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Task:
    name: str
    title: str
    steps: int  # the paper's budget (env steps per seed)
    options: tuple[int, ...]  # Figure 1's option counts
    sb3_env: str | None  # host env for Figure 2's SB3 PPO
    host: bool = False  # host-stepped in our trainer (not vmappable; slow)


TASKS = {
    "inverted_pendulum": Task("inverted_pendulum", "InvertedPendulum-v5", 500_000, (1, 2, 4),
                              "gym:InvertedPendulum-v5"),
    "walker2d": Task("walker2d", "Walker2d-v5", 500_000, (1, 2, 4), "gym:Walker2d-v5"),
    "quadx_waypoints": Task("quadx_waypoints", "QuadX-Waypoints (JAX twin)", 1_500_000, (1, 2),
                            "pyflyt:QuadX-Waypoints-v4"),
}
DEFAULT_TASKS = ("inverted_pendulum", "walker2d", "quadx_waypoints")
SMALL = {  # --small: SB3 steps / seeds per task (our runs: configs/sweeps/*_small.yaml)
    "inverted_pendulum": (150_000, 2), "walker2d": (50_000, 2), "quadx_waypoints": (20_000, 1)}
COLORS = {"1 option": "C0", "2 options": "C1", "4 options": "C2", "ours: PPO": "C3",
          "SB3 PPO": "C4", "1 option (PyFlyt)": "C9", "2 options (PyFlyt)": "C8",
          "ours: PPO (PyFlyt)": "C6"}
HOST_SUFFIX = " (PyFlyt)"  # --runs folders of a host env drawn beside a task's on-device sweep


def spec_path(fig: str, task: str, small: bool, kind: str = "") -> Path:
    return ROOT / "configs" / "sweeps" / f"{fig}{kind}_{task}{'_small' if small else ''}.yaml"


# ------------------------------------------------------------------------------------------------
# running


def _prepare(spec: sweep_spec.SweepSpec, out: Path) -> None:
    """Create the sweep folder, or check an existing one holds this very sweep (then it resumes)."""
    sweep_folder.open_spec_folder(spec, out, "figures")


def run_task_sweep(spec_file: Path, out: Path, seeds: int | None, gpus: int, progress: bool,
                   overrides: dict[str, Any] | None = None, jobs_per_gpu: int = 1) -> float:
    """Run (or resume) one task's sweep; returns the wall seconds of this call.

    Cells that differ only in option count run as one packed program (`oc_jax.run.sweep`).
    With gpus x jobs_per_gpu > 1, each remaining static group is its own subprocess,
    jobs_per_gpu of them sharing a GPU (each gets 1/jobs_per_gpu of its memory): one group's
    compilation (CPU) then overlaps another's training (GPU)."""
    spec = sweep_spec.make_spec(spec_file, overrides=overrides, seeds=seeds)
    _prepare(spec, out)
    t0 = time.perf_counter()
    if gpus * jobs_per_gpu <= 1:
        s = sw.run_sweep(None, out, resume=True, progress=progress)
        if s["interrupted"] is not None:
            print(f"figures: stopped (signal {s['interrupted']}); "
                  + (f"{out} is complete" if s.get("finished") else
                     f"rerun the same command to resume {out} from its checkpoints"), file=sys.stderr)
            raise SystemExit(128 + s["interrupted"])
    else:  # one subprocess per program (option counts are packed into one), each on a free GPU
        keys = sweep_spec.split_keys(spec)
        jobs = sorted({tuple((k, sweep_spec.fmt_value(c.setting[k])) for k in keys)
                       for c in sweep_spec.cells(spec)})
        free: queue.Queue[int] = queue.Queue()
        for i in range(gpus * jobs_per_gpu):
            free.put(i % gpus)
        mem = {"XLA_PYTHON_CLIENT_MEM_FRACTION": f"{0.9 / jobs_per_gpu:.2f}"} if jobs_per_gpu > 1 else {}

        def one(job):
            gpu = free.get()
            try:
                cmd = [*sweep_command(out), *(["--only", *[f"{k}={v}" for k, v in job]] if job else [])]
                env = {**os.environ, **mem, "CUDA_VISIBLE_DEVICES": str(gpu)}
                return subprocess.run(cmd, env=env, cwd=ROOT).returncode
            finally:
                free.put(gpu)

        with futures.ThreadPoolExecutor(gpus * jobs_per_gpu) as pool:
            rcs = list(pool.map(one, jobs))
        sweep_report.write_table(out, spec)
        if any(rcs):
            print(f"figures: {sum(1 for r in rcs if r)} sweep process(es) failed in {out}", file=sys.stderr)
    return time.perf_counter() - t0


def run_task_sweeps_at_once(specs: list[tuple[str, Path, Path]], jobs: int, seeds: int | None,
                            overrides: dict[str, Any] | None = None) -> dict[str, float]:
    """Run (or resume) several tasks' sweeps side by side, `jobs` at a time, one `oc-jax sweep
    --resume` process each, in the order given; returns each task's wall seconds.

    `specs`: (task name, spec file, sweep folder). Every folder is created (and its spec checked)
    here first, so a bad spec stops the call before anything trains. On a CPU one task's program
    leaves cores idle (its single-threaded XLA ops, the gaps between callbacks), so two tasks on a
    2-core CPU fill them; each cell is the same program with the same keys as when run alone.
    SIGINT / SIGTERM go on to the sweep processes (each checkpoints and stops); this call then
    exits 130 / 143 with one line, and a rerun resumes."""
    import signal

    for _, spec_file, out in specs:
        _prepare(sweep_spec.make_spec(spec_file, overrides=overrides, seeds=seeds), out)
    procs: dict[str, subprocess.Popen] = {}
    walls: dict[str, float] = {}
    got: list[int] = []

    def forward(signum, _frame):
        got.append(signum)
        for pr in list(procs.values()):
            if pr.poll() is None:
                pr.send_signal(signum)

    def one(item: tuple[str, Path, Path]) -> int:
        name, _, out = item
        if got:
            return 0
        t0 = time.perf_counter()
        procs[name] = pr = subprocess.Popen(sweep_command(out), cwd=ROOT, start_new_session=True)
        if got:  # a signal that came while it started
            pr.send_signal(got[0])
        rc = pr.wait()
        walls[name] = time.perf_counter() - t0
        print(f"figures: {name} {'done' if rc == 0 else f'exit {rc}'} in {walls[name]:.0f} s",
              flush=True)
        return rc

    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with futures.ThreadPoolExecutor(max(1, jobs)) as pool:
            rcs = list(pool.map(one, specs))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    for _, _, out in specs:
        sweep_report.write_table(out, sweep_folder.read_spec(out))
    if got:
        print(f"figures: interrupted; rerun the same command to resume {specs[0][2].parent}",
              file=sys.stderr)
        raise SystemExit(128 + got[0])
    if any(rcs):
        raise SystemExit(f"figures: {sum(1 for r in rcs if r)} task sweep(s) failed; rerun the same "
                         "command to resume")
    return walls


def sweep_command(out: Path) -> list[str]:
    """The process that runs (or resumes) the sweep folder `out`."""
    return [sys.executable, "-m", "oc_jax", "sweep", "--resume", str(out), "--no-progress"]


def default_task_jobs(small: bool, n_tasks: int) -> int:
    """Tasks run at once by default: on a CPU with --small, one per core (at most one per task);
    otherwise 1 (a GPU runs one program at a time best; --gpus / --jobs-per-gpu split it)."""
    if not small or n_tasks < 2:
        return 1
    import jax

    return min(n_tasks, os.cpu_count() or 1) if jax.default_backend() == "cpu" else 1


def _sb3_job(args: tuple[str, int, int, str]) -> str:
    from experiments.paper.sb3_ppo import run_sb3

    env, steps, seed, out = args
    run_sb3(env, steps, seed, out)
    return out


def run_sb3_task(task: Task, out: Path, steps: int, seeds: int, workers: int) -> float:
    """SB3 PPO seeds 0..seeds-1 on task.sb3_env (finished seeds are skipped)."""
    todo = [(task.sb3_env, steps, s, str(out / f"seed={s}")) for s in range(seeds)
            if not (out / f"seed={s}" / "summary.json").is_file()]
    t0 = time.perf_counter()
    if workers <= 1:
        for job in todo:
            _sb3_job(job)
    else:
        with futures.ProcessPoolExecutor(workers) as pool:
            list(pool.map(_sb3_job, todo))
    return time.perf_counter() - t0


# ------------------------------------------------------------------------------------------------
# collecting and drawing


def _option_label(k: int) -> str:
    return f"{k} option{'s' if k != 1 else ''}"


def sweep_curves(d: Path, label_fn) -> tuple[dict[str, list[dict]], dict[str, Any]]:
    """Finished cells' rows of a sweep folder grouped by `label_fn(cell)`; plus a status summary."""
    from oc_jax.run.metrics import read_metrics

    if not (d / folders.SWEEP_FILE).is_file():
        return {}, {"missing": True}
    spec = sweep_folder.read_spec(d)
    groups: dict[str, list[dict]] = {}
    status = {"done": 0, "failed": 0, "pending": 0, "total_steps": spec.base["total_steps"],
              "num_envs": spec.base["num_envs"], "seeds": len(spec.seeds)}
    for c in sweep_spec.cells(spec):
        st = sweep_folder.cell_status(d, c)
        status[st] += 1
        if st == "done":
            groups.setdefault(label_fn(c), []).extend(read_metrics(sweep_folder.cell_dir(d, c)))
    return groups, status


def sb3_curves(d: Path) -> tuple[list[dict], dict[str, Any]]:
    """Finished seeds' rows of an SB3 task folder (seed=*/ run folders of experiments/paper/sb3_ppo.py);
    plus a status summary. Seeds without a finished summary (cut off, resumable) are counted as
    pending and not drawn."""
    from oc_jax.run.metrics import has_metrics, read_metrics

    rows, n, pending, unkept, steps = [], 0, 0, 0, 0
    for s in sorted(d.glob("seed=*")):
        path = s / "summary.json"
        summary = json.loads(path.read_text()) if path.is_file() else {}
        if summary.get("status") == "done" and not has_metrics(s):
            unkept += 1  # finished, its per-update metrics not kept (the summary is): not drawn
        elif summary.get("status") == "done":
            rows.extend(read_metrics(s))
            n += 1
            steps = max(steps, summary["env_steps_per_seed"])
        else:
            pending += 1
    return rows, {"done": n, "pending": pending, "unkept": unkept, "missing": n == 0,
                  "total_steps": steps}


class Panel:
    def __init__(self, task: Task, curves: dict[str, stats.CurveStats], note: str, missing: str):
        self.task, self.curves, self.note, self.missing = task, curves, note, missing


def draw(panels: list[Panel], fig_name: str, suptitle: str, small_note: str | None, out: Path) -> None:
    folders.check_outputs([out / f"{fig_name}{x}" for x in (".png", ".pdf", "_curves.csv",
                                                           "_seeds.csv", "_final.csv", "_final.md")])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oc_jax.report.plots import draw_curves

    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, p in zip(axes[0], panels):
        if p.curves:
            draw_curves(ax, p.curves, COLORS)
            ax.legend(fontsize=8, loc="lower right")
        else:
            ax.set_xticks([])
            ax.set_yticks([])
        ax.set_title(f"{p.task.title}\n{p.note}", fontsize=9)
        if p.missing:  # wrapped to the panel; kept out of tight_layout so the axes keep their size
            text = "\n".join(textwrap.fill(line, 50) for line in p.missing.splitlines())
            ax.text(0.5, 0.5 if not p.curves else 0.97, text, transform=ax.transAxes, ha="center",
                    va="center" if not p.curves else "top", fontsize=7, color="firebrick",
                    in_layout=False,
                    bbox=dict(boxstyle="round", fc="mistyrose", ec="firebrick", alpha=0.85))
    fig.suptitle(suptitle, fontsize=10)
    if small_note:
        fig.text(0.5, 0.005, small_note, ha="center", va="bottom", fontsize=9, color="darkred",
                 weight="bold")
    fig.tight_layout(rect=(0, 0.04 if small_note else 0, 1, 0.93))
    for ext in ("png", "pdf"):
        folders.save_figure(fig, out / f"{fig_name}.{ext}", dpi=130)
    plt.close(fig)


def write_tables(panels: list[Panel], fig_name: str, out: Path) -> list[dict[str, Any]]:
    finals = []
    with folders.open_output(out / f"{fig_name}_curves.csv", newline="") as fc, \
            folders.open_output(out / f"{fig_name}_seeds.csv", newline="") as fs:
        wc, ws = csv.writer(fc), csv.writer(fs)
        wc.writerow(["task", "curve", "env_steps", "mean", "ci_low", "ci_high", "n_seeds"])
        ws.writerow(["task", "curve", "seed", "env_steps", "return"])
        for p in panels:
            for label, cs in p.curves.items():
                for j, x in enumerate(cs.edges):
                    wc.writerow([p.task.name, label, int(x), _num(cs.mean[j]), _num(cs.lo[j]),
                                 _num(cs.hi[j]), len(cs.seeds)])
                    for i, s in enumerate(cs.seeds):
                        ws.writerow([p.task.name, label, s, int(x), _num(cs.per_seed[i, j])])
                last = stats.final_returns(cs.per_seed)
                finals.append({"task": p.task.name, "curve": label,
                               "final_window_steps": int(round(0.1 * len(cs.edges))) * stats.BIN_STEPS,
                               **stats.summarize(last)})
    keys = ["task", "curve", "n", "mean", "mean_lo", "mean_hi", "iqm", "iqm_lo", "iqm_hi",
            "final_window_steps"]
    with folders.open_output(out / f"{fig_name}_final.csv", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows({k: _num(r[k]) if isinstance(r[k], float) else r[k] for k in keys} for r in finals)
    lines = ["| task | curve | seeds | final return, mean [95% CI] | IQM [95% CI] |",
             "|---|---|---|---|---|"]
    for r in finals:
        lines.append(f"| {r['task']} | {r['curve']} | {r['n']} | {_ci(r, 'mean')} | {_ci(r, 'iqm')} |")
    lines.append("")
    lines.append("Final return: each seed's mean 5000-step-binned episode return over the last 10 % of "
                 "training; CIs: percentile bootstrap over seeds (2000 resamples).")
    folders.write_text(out / f"{fig_name}_final.md", "\n".join(lines) + "\n")
    return finals


def _num(v: float) -> str:
    return "" if v is None or not np.isfinite(v) else f"{v:.4g}"


def _ci(r: dict[str, Any], k: str) -> str:
    if not np.isfinite(r[k]):
        return "n/a"
    if not np.isfinite(r[f"{k}_lo"]):
        return f"{r[k]:.1f} [n/a]"
    return f"{r[k]:.1f} [{r[f'{k}_lo']:.1f}, {r[f'{k}_hi']:.1f}]"


def _status_note(st: dict[str, Any], envs: bool = True) -> str:
    if st.get("missing"):
        return ""
    if "runs" in st:  # plain run folders (--runs)
        bits = [f"{st['total_steps'] / 1e3:.0f}k steps"]
        if envs and st.get("num_envs"):
            bits.append(f"{st['num_envs']} envs/seed")
        bits.append(f"{st['seeds']} seeds in {st['runs']} run folder(s)" if st.get("seeds", 1) > st["runs"]
                    else f"{st['runs']} run folder(s)")
        if st["pending"]:
            bits.append(f"{st['pending']} unfinished (budget {st['budget'] / 1e3:.0f}k; drawn to the "
                        "step all runs reached)")
        return ", ".join(bits)
    bits = [f"{st['total_steps'] / 1e3:.0f}k steps"]
    if envs and "num_envs" in st:
        bits.append(f"{st['num_envs']} envs/seed")
    if st.get("pending") or st.get("failed"):
        bits.append(f"{st['done']} done, {st.get('failed', 0)} failed, {st.get('pending', 0)} pending cells")
    return ", ".join(bits)


def _stats(groups: dict[str, list[dict]], total: int) -> dict[str, stats.CurveStats]:
    return {k: stats.curve_stats(v, total) for k, v in groups.items() if v}


EXTRA_RUNS: dict[str, list[Path]] = {}  # task -> finished `oc-jax train` run folders (--runs)


def run_curves(dirs: list[Path], label_fn=lambda cfg: _option_label(cfg.num_options)
               ) -> tuple[dict[str, list[dict]], dict[str, Any]]:
    """Rows of plain `oc-jax train` run folders grouped by `label_fn(config)` (default: option
    count; e.g. the host-stepped QuadX runs, trained one seed at a time), with a status summary
    like `sweep_curves`'."""
    from oc_jax.core.config import load
    from oc_jax.run.metrics import read_metrics

    groups: dict[str, list[dict]] = {}
    reached, budget, done, seeds, envs = [], 0, 0, 0, set()
    for d in dirs:
        cfg = load(d / "config.yaml")
        seeds += cfg.num_seeds
        envs.add(cfg.num_envs)
        rows = read_metrics(d)
        reached.append(max((int(r["env_steps"]) for r in rows), default=0))
        steps = cfg.num_iterations * cfg.horizon  # what a finished run reaches (whole updates)
        budget = max(budget, steps)
        done += reached[-1] >= steps
        groups.setdefault(label_fn(cfg), []).extend(
            {**r, "seed": f"{d.name}/{r.get('seed', 0)}"} for r in rows)
    # unfinished runs: bin only up to the step every run has reached (no forward-filled tail)
    total = min(reached + [budget])
    return groups, {"done": done, "pending": len(dirs) - done, "total_steps": total, "runs": len(dirs),
                    "budget": budget, "seeds": seeds, "num_envs": envs.pop() if len(envs) == 1 else None}


def _is_host_run(d: Path) -> bool:
    """A --runs folder trained on a host-stepped env (PyFlyt or gymnasium), not on device."""
    from oc_jax.core.config import load

    return ":" in load(d / "config.yaml").env


def with_extra_runs(task: str, groups: dict[str, list[dict]], st: dict[str, Any], label_fn
                    ) -> tuple[dict[str, list[dict]], dict[str, Any]]:
    """Add the task's --runs folders. On-device runs (e.g. a resumable 16-seed `oc-jax train` on
    the QuadX twin) join the panel's own curves; host-stepped runs (e.g. single-seed PyFlyt) are the
    panel when nothing on device is there, and are drawn beside it with HOST_SUFFIX otherwise."""
    if task not in EXTRA_RUNS:
        return groups, st
    device, host = [], []
    for d in EXTRA_RUNS[task]:
        (host if _is_host_run(d) else device).append(d)
    if device:
        dev, st_dev = run_curves(device, label_fn)
        st = st_dev if not groups else {**st, "total_steps": min(st.get("total_steps", st_dev["total_steps"]),
                                                                 st_dev["total_steps"])}
        for k, v in dev.items():
            groups.setdefault(k, []).extend(v)
    if not host:
        return groups, st
    extra, st_extra = run_curves(host, label_fn)
    if not groups:
        return extra, st_extra
    for k, v in extra.items():
        groups[k + HOST_SUFFIX] = v
    st = {**st, "total_steps": min(st.get("total_steps", st_extra["total_steps"]), st_extra["total_steps"])}
    return groups, st


def figure1(out: Path, small: bool, size_note: str | None) -> list[dict[str, Any]]:
    panels = []
    for t in TASKS.values():
        d = out / "figure1" / t.name
        groups, st = sweep_curves(d, lambda c: _option_label(c.config.num_options))
        groups, st = with_extra_runs(t.name, groups, st, lambda cfg: _option_label(cfg.num_options))
        order = {_option_label(k): k for k in (1, 2, 4)}
        order.update({k + HOST_SUFFIX: v + 10 for k, v in order.items()})
        groups = dict(sorted(groups.items(), key=lambda kv: order.get(kv[0], 99)))
        missing = ""
        if not groups:
            missing = (f"not run: {t.title} ({t.steps / 1e6:g}M steps, {'/'.join(map(str, t.options))} "
                       "options)\n" + ("host-stepped (PyBullet): ~2.4 h per seed on a 2-core CPU;\n"
                                       if t.host else "") +
                       "run: python -m experiments.paper.figures figure1\n"
                       f"--tasks {t.name}{' --small' if small else ''}")
        panels.append(Panel(t, _stats(groups, st.get("total_steps", t.steps)), _status_note(st), missing))
    title = ("Figure 1 (reproduction): Option-Critic with intra-option PPO, lr 1e-4, eps 0.15, T = 5000\n"
             "mean over seeds (n per curve) and 95% bootstrap CI; 5000-step bins")
    draw(panels, "figure1", title, size_note, out)
    return write_tables(panels, "figure1", out)


def figure2(out: Path, small: bool, size_note: str | None) -> list[dict[str, Any]]:
    panels = []
    for t in TASKS.values():
        d = out / "figure2" / t.name
        groups, st = sweep_curves(d, lambda c: "ours: PPO")
        groups, st = with_extra_runs(t.name, groups, st, lambda cfg: "ours: PPO")
        rows, st_sb3 = sb3_curves(out / "figure2" / "sb3" / t.name)
        # bin over our budget (SB3 overshoots to a multiple of its 2048-step rollout; those rows drop)
        total = st.get("total_steps") or st_sb3.get("total_steps") or t.steps
        if rows:
            groups["SB3 PPO"] = rows
        cs = _stats(groups, total)
        missing = []
        if st.get("missing") and t.host:  # host-stepped: one `oc-jax train` per seed, then --runs
            missing.append(f"ours (algo: ppo) not run: oc-jax train --config configs/ppo_{t.name}.yaml "
                           f"--out DIR, then figure2 --runs {t.name}=DIR")
        elif st.get("missing"):
            missing.append(f"ours (algo: ppo) not run: experiments/paper/figures.py figure2 --tasks {t.name}"
                           f"{' --small' if small else ''}")
        sb3_cmd = (f"experiments/paper/figures.py figure2 --no-ours --tasks {t.name}"
                   f"{' --small' if small else ''} (sb3 extra)")
        if st_sb3["missing"] and st_sb3["pending"]:
            missing.append(f"SB3 PPO ({t.sb3_env}): {st_sb3['pending']} seeds unfinished; {sb3_cmd} "
                           "resumes them")
        elif st_sb3["missing"] and st_sb3["unkept"]:
            missing.append(f"SB3 PPO ({t.sb3_env}): {st_sb3['unkept']} seeds finished, their "
                           "per-update metrics not kept (finals in their summary.json); not drawn")
        elif st_sb3["missing"]:
            missing.append(f"SB3 PPO ({t.sb3_env}) not run: {sb3_cmd}")
        sb3_note = st_sb3["done"] and (f"SB3: {st_sb3['done']} seeds, {st_sb3['total_steps'] / 1e3:.0f}k "
                                       "steps" + (f" ({st_sb3['pending']} unfinished, not drawn)"
                                                  if st_sb3["pending"] else ""))
        note = ", ".join(x for x in [_status_note(st) and f"ours: {_status_note(st)}", sb3_note] if x)
        panels.append(Panel(t, cs, note, "\n".join(missing)))
    title = ("Figure 2 (reproduction): PPO, ours (same JAX program, algo: ppo) beside Stable-Baselines3 "
             "PPO (defaults, gymnasium v5 envs)\nmean over seeds and 95% bootstrap CI; 5000-step bins")
    draw(panels, "figure2", title, size_note, out)
    return write_tables(panels, "figure2", out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Reproduce the paper's Figure 1 / Figure 2")
    p.add_argument("figure", choices=("figure1", "figure2"))
    p.add_argument("--small", action="store_true", help="2-core-CPU size (<= 30 min): fewer seeds/steps")
    p.add_argument("--out", help="output folder (default experiments/results/figures[_small])")
    p.add_argument("--tasks", nargs="+", choices=tuple(TASKS),
                   help=f"tasks to run (default {' '.join(DEFAULT_TASKS)}); all are drawn")
    p.add_argument("--seeds", type=int, help="seeds per curve (default: 16, or the small spec's)")
    p.add_argument("--gpus", type=int, default=1, help="run sweep groups on this many GPUs at once")
    p.add_argument("--jobs-per-gpu", type=int, default=1,
                   help="sweep groups sharing one GPU at once (compilation overlaps training)")
    p.add_argument("--task-jobs", type=int,
                   help="figure1: tasks run at once, one process each (default: with --small on a CPU, "
                        "one per core; else 1)")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override the base config of every task's sweep (e.g. total_steps=50000 for a "
                        "smoke run; stamped on the figure)")
    p.add_argument("--draw-only", action="store_true", help="run nothing; draw from finished runs")
    p.add_argument("--runs", nargs="+", default=[], metavar="TASK=RUN_DIR",
                   help="draw TASK's panel from these `oc-jax train` run folders instead of its sweep "
                        "(figure1: grouped by num_options; figure2: our PPO runs), e.g. "
                        "quadx_waypoints=runs/quadx-1opt")
    p.add_argument("--no-sb3", action="store_true", help="figure2: skip Stable-Baselines3 runs")
    p.add_argument("--no-ours", action="store_true", help="figure2: skip our PPO runs")
    p.add_argument("--sb3-workers", type=int, default=max(1, min(16, (os.cpu_count() or 2) - 1)),
                   help="SB3 runs in parallel processes (default: cores - 1)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.gpus < 1 or a.jobs_per_gpu < 1 or (a.task_jobs is not None and a.task_jobs < 1):
        p.error(f"--gpus, --jobs-per-gpu and --task-jobs: must be integers >= 1 (got {a.gpus}, "
                f"{a.jobs_per_gpu}, {a.task_jobs})")
    EXTRA_RUNS.clear()
    for item in a.runs:
        task, sep, run = item.partition("=")
        if not sep or task not in TASKS:
            p.error(f"--runs: expected TASK=RUN_DIR with TASK one of {', '.join(TASKS)}, got '{item}'")
        if not has_metrics(run) or not (Path(run) / "config.yaml").is_file():
            p.error(f"--runs: '{run}' is not an oc-jax run folder (no config.yaml / metrics.jsonl)")
        EXTRA_RUNS.setdefault(task, []).append(Path(run))
    out = Path(a.out) if a.out else ROOT / "experiments" / "results" / f"figures{'_small' if a.small else ''}"
    out.mkdir(parents=True, exist_ok=True)
    tasks = [TASKS[t] for t in (a.tasks or DEFAULT_TASKS)]
    timing_path = out / f"{a.figure}_timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    overrides = parse_overrides(a.set)
    note = None
    if a.small or overrides or (a.seeds is not None and a.seeds < 16):
        note = ("SMALL CPU VERSION (--small): few seeds, fewer steps and envs than the paper -- a smoke "
                "test of the pipeline, not the paper's statistics" if a.small else "REDUCED RUN")
        extra = ([f"--seeds {a.seeds}"] if a.seeds else []) + list(a.set)
        if extra:
            note += f" (overrides: {' '.join(extra)})"
    draw_fig = figure1 if a.figure == "figure1" else figure2

    def save_timing() -> None:  # after every task: wall times, and per program from the cells
        for t in tasks:
            d = out / a.figure / t.name
            if (d / "cells.csv").is_file():
                rows = list(csv.DictReader(open(d / "cells.csv")))
                progs = {(r.get("num_options", ""), r["compile_seconds"], r["train_seconds"],
                          r["group_size"]) for r in rows if r["status"] == "done"}
                timing[f"{t.name}_programs"] = [
                    {"num_options": k, "compile_seconds": c, "train_seconds": tr, "runs": n}
                    for k, c, tr, n in sorted(progs)]
        folders.write_text(timing_path, json.dumps(timing, indent=2))

    import importlib.util

    have_sb3 = importlib.util.find_spec("stable_baselines3") is not None
    task_jobs = 1
    if not a.draw_only and a.figure == "figure1" and a.gpus * a.jobs_per_gpu <= 1:
        task_jobs = a.task_jobs or default_task_jobs(a.small, len(tasks))
    if task_jobs > 1:
        t0 = time.perf_counter()
        walls = run_task_sweeps_at_once(
            [(t.name, spec_path("figure1", t.name, a.small), out / "figure1" / t.name) for t in tasks],
            task_jobs, a.seeds, overrides)
        for t in tasks:
            timing.setdefault(t.name, []).append({"wall_seconds": round(walls.get(t.name, 0.0), 1),
                                                  "task_jobs": task_jobs})
        timing.setdefault("figure", []).append({"wall_seconds": round(time.perf_counter() - t0, 1),
                                                "task_jobs": task_jobs})
        save_timing()
    elif not a.draw_only:
        for t in tasks:
            if a.figure == "figure1":
                wall = run_task_sweep(spec_path("figure1", t.name, a.small), out / "figure1" / t.name,
                                      a.seeds, a.gpus, not a.no_progress, overrides, a.jobs_per_gpu)
                timing.setdefault(t.name, []).append({"wall_seconds": round(wall, 1), "gpus": a.gpus,
                                                      "jobs_per_gpu": a.jobs_per_gpu})
                save_timing()
                draw_fig(out, a.small, note)  # a figure after every task, in case a later one is cut off
            else:
                if not a.no_ours:
                    spec = spec_path("figure2", t.name, a.small, "_ppo")
                    try:
                        wall = run_task_sweep(spec, out / "figure2" / t.name, a.seeds, a.gpus,
                                              not a.no_progress, overrides, a.jobs_per_gpu)
                        timing.setdefault(t.name, []).append({"ours_wall_seconds": round(wall, 1)})
                    except (sweep_spec.SweepError, ConfigError) as e:  # e.g. algo: ppo not on main yet
                        print(f"figures: our PPO on {t.name} not run: {e}", file=sys.stderr)
                if not a.no_sb3 and t.sb3_env and not have_sb3:
                    print("figures: SB3 not installed (pip install -e '.[sb3]'); SB3 curves skipped",
                          file=sys.stderr)
                elif not a.no_sb3 and t.sb3_env:
                    steps, seeds = SMALL[t.name] if a.small else (t.steps, 16)
                    seeds = a.seeds or seeds
                    steps = int(overrides.get("total_steps", steps))
                    wall = run_sb3_task(t, out / "figure2" / "sb3" / t.name, steps, seeds,
                                        min(a.sb3_workers, seeds))
                    timing.setdefault(t.name, []).append({"sb3_wall_seconds": round(wall, 1),
                                                          "sb3_workers": min(a.sb3_workers, seeds)})
                save_timing()
                draw_fig(out, a.small, note)
    finals = draw_fig(out, a.small, note)
    print(f"{a.figure}: {out / (a.figure + '.png')} (+ .pdf, _curves.csv, _seeds.csv, _final.csv/.md)")
    for r in finals:
        print(f"  {r['task']:18s} {r['curve']:12s} n={r['n']:2d}  final mean {_ci(r, 'mean'):28s} "
              f"IQM {_ci(r, 'iqm')}")
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "figures"))
