"""Every generated results table of README.md and docs/, written from the committed data.

A doc holds a generated table between two markers, `<!-- table:NAME -->` and `<!-- /table:NAME -->`;
`python -m experiments.paper.tables` rewrites what lies between them from `TABLES[NAME]()`, and
`--check` writes nothing and exits 1 naming every table whose text differs (tests/test_results_tables.py
runs it byte for byte). Each table function reads only files under experiments/results/: per-seed
finals (`figureK_seeds.csv`, `ablation.json`, `options_vs_ppo.json`, `remedies.json`) and, for the
hardware, jax version, task and physics, the fields each run recorded (a cell's `summary.json` and
`config.yaml`, a figure's or script's timing file). A field a run did not record is printed as "not
recorded"; nothing about a machine is typed here.

Statistics are `oc_jax.report.stats`: a seed's final return is its mean binned return over the last
10 % of training, then the mean or IQM over seeds with a 95 % percentile bootstrap CI. Seeds are
sorted numerically before the bootstrap (the resamples index the seeds in that order). CI ends
carry Monte-Carlo noise: measured on Figure 1's committed 16-seed cells (H100 run, mean and IQM,
10 resample seeds), one end's standard deviation is 1.3 % of the interval's width (median; at most
2.5 %) at stats' 2000 resamples and 0.34 % (at most 1.4 %) at 20,000, and reordering the seeds
moves an end as much as changing the resample seed does. So every CI here uses `N_RESAMPLES` =
20,000, drawn with `DRAWS` = 8 resample seeds (0-7): an end is the median of its 8 draws, printed to
the finest decimal place (never finer than the point estimate) whose unit exceeds the spread of the
8 draws. Another resample seed or seed order moves a printed end by at most about one unit of its
last digit; the digits beyond it, which the bootstrap does not fix, are not printed.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import json
import re
import sys
from collections import defaultdict
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from oc_jax.report import stats
from oc_jax.run import folders, provenance

REPO = Path(__file__).resolve().parents[2]
RES = REPO / "experiments" / "results"
DOCS = (
    "README.md",
    "docs/results.md",
    "docs/options.md",
    "docs/benchmarks.md",
    "docs/quadx.md",
    "docs/guide.md",
)
N_RESAMPLES = 20_000
DRAWS = 8
NOT_RECORDED = "not recorded"
MINUS = "\u2212"
REGION = re.compile(r"(<!-- table:([\w-]+) -->\n)(.*?)(<!-- /table:\2 -->)", re.S)

TABLES: dict[str, Callable[[], str]] = {}


def table(fn: Callable[[], str]) -> Callable[[], str]:
    TABLES[fn.__name__] = fn
    return fn


# ---------------------------------------------------------------------------------------- numbers


def num(v: float, d: int = 1) -> str:
    """v with d decimals (d < 0: rounded to 10^-d), the minus sign as U+2212."""
    if v is None or not np.isfinite(v):
        return "n/a"
    s = f"{round(float(v), d):.{max(d, 0)}f}"
    return s.replace("-", MINUS) if s.lstrip("-").strip("0.") else s.lstrip("-")


def seed_key(s: Any) -> tuple:
    """Numeric order for seed ids: 2 < 10; 'run/3' sorts by its prefix, then 3."""
    parts = re.split(r"(\d+)", str(s))
    return tuple(int(p) if p.isdigit() else p for p in parts)


def _stat_fn(stat: str):
    return np.mean if stat == "mean" else (lambda a, axis=0: stats.iqm(a, axis=axis))


@cache
def _draws(finals: tuple[float, ...], stat: str) -> np.ndarray:
    """[DRAWS, 2] bootstrap CI ends of `stat` over the finals, one row per resample seed."""
    x = np.asarray(finals, dtype=float)[:, None]
    return np.array(
        [
            [float(e[0]) for e in stats.bootstrap_ci(x, _stat_fn(stat), n_resamples=N_RESAMPLES, seed=r)]
            for r in range(DRAWS)
        ]
    )


def stable_end(draws: np.ndarray, d: int) -> str:
    """One CI end from its DRAWS resample seeds: their median, printed at the finest place (at most
    d decimals) whose unit exceeds the draws' spread (max - min)."""
    spread = float(np.ptp(draws))
    dd = d
    while dd > -5 and 10.0**-dd <= spread:
        dd -= 1
    return num(float(np.median(draws)), dd)


def point(finals: list[float], stat: str = "mean") -> float:
    x = np.asarray(finals, dtype=float)
    return float(np.mean(x)) if stat == "mean" else float(stats.iqm(x))


def ci(finals: list[float], stat: str = "mean", d: int = 1) -> str:
    """'m [lo, hi]' of per-seed finals (already in numeric seed order); n < 2: 'm'."""
    x = tuple(float(v) for v in finals)
    m = num(point(list(x), stat), d)
    if len(x) < 2:
        return m
    dr = _draws(x, stat)
    return f"{m} [{stable_end(dr[:, 0], d)}, {stable_end(dr[:, 1], d)}]"


# ------------------------------------------------------------------------------------ recorded data


def _read_yaml(path: Path) -> dict[str, Any]:
    import yaml

    return yaml.safe_load(path.read_text()) if path.is_file() else {}


@cache
def seeds_csv(path: Path) -> dict[tuple[str, str], tuple[list[str], np.ndarray]]:
    """figureK_seeds.csv -> {(task, curve): (seed ids in numeric order, binned returns [seeds, bins])}."""
    by: dict = defaultdict(lambda: defaultdict(dict))
    with open(path) as f:
        for r in csv.DictReader(f):
            v = float(r["return"]) if r["return"] not in ("", "nan") else np.nan
            by[(r["task"], r["curve"])][r["seed"]][int(r["env_steps"])] = v
    out = {}
    for k, seeds in by.items():
        steps = sorted(next(iter(seeds.values())))
        order = sorted(seeds, key=seed_key)
        out[k] = order, np.array([[seeds[s].get(t, np.nan) for t in steps] for s in order])
    return out


def finals_of(path: Path, task: str, curve: str) -> list[float]:
    _, y = seeds_csv(path)[(task, curve)]
    return [float(v) for v in stats.final_returns(y)]


def curve_at(path: Path, task: str, curve: str, step: int) -> float:
    """The mean over seeds of the binned return in the bin ending at `step`."""
    seeds, y = seeds_csv(path)[(task, curve)]
    return float(np.mean(y[:, step // stats.BIN_STEPS - 1]))


def describe(summary: dict[str, Any]) -> str:
    """A cell's or run's recorded hardware and versions, in words: `provenance.describe` of its
    `runtime` (what `provenance.record()` wrote) where it has one; for older data, which has none,
    its `device_kind` / `device` and `jax` fields ("not recorded" for what it lacks)."""
    if isinstance(summary.get("runtime"), dict):
        return provenance.describe(summary["runtime"])
    acc = summary.get("device_kind")
    device = str(summary.get("device", ""))
    if acc and acc != "cpu":
        where = str(acc)
    elif device and not re.fullmatch(r"(cpu|cuda|gpu|tpu|rocm):\d+", device):
        return device  # not a jax device (e.g. SB3's "cpu (torch, 1 thread)"): as recorded
    elif device.startswith("cpu"):
        where = f"CPU (model {NOT_RECORDED})"
    elif device:
        where = f"GPU (model {NOT_RECORDED})"
    else:
        where = f"device {NOT_RECORDED}"
    return f"{where}, jax {summary.get('jax') or NOT_RECORDED}"


def cells_of(sweep_dir: Path) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """[(summary.json, config.yaml)] of a sweep folder's cells, or of a run folder itself."""
    dirs = sorted((sweep_dir / "cells").glob("*")) if (sweep_dir / "cells").is_dir() else [sweep_dir]
    out = []
    for d in dirs:
        s = d / "summary.json"
        if s.is_file():
            out.append((json.loads(s.read_text()), _read_yaml(d / "config.yaml")))
    return out


def recorded(items: list[str]) -> str:
    """Distinct recorded values in first-seen order, joined by ' / '."""
    return " / ".join(dict.fromkeys(items)) or NOT_RECORDED


def sweep_hardware(sweep_dir: Path) -> str:
    return recorded([describe(s) for s, _ in cells_of(sweep_dir)])


def sweep_task(sweep_dir: Path) -> str:
    """The env and physics the cells recorded, e.g. 'InvertedPendulum-v5, physics auto'."""
    out = []
    for s, c in cells_of(sweep_dir):
        env = s.get("env") or c.get("env") or NOT_RECORDED
        phys = s.get("physics") or c.get("physics")
        out.append(
            f"{env}, physics {phys}" if phys else f"`{env}` (brax port)" if env in BRAX_PORTS else str(env)
        )
    return recorded(out)


BRAX_PORTS = ("inverted_pendulum", "walker2d", "hopper", "halfcheetah", "ant", "humanoid")


def timing_hardware(path: Path, task: str | None = None) -> str:
    """The `hardware` field of a figure's timing json (per task or for all), its first clause."""
    h = json.loads(path.read_text()).get("hardware") if path.is_file() else None
    if isinstance(h, dict):
        h = h.get(task)
    if not h:
        return NOT_RECORDED
    return re.split(r"[;:]|, program", h)[0].strip()


# -------------------------------------------------------------------------------- Figure 1, H200

H200 = RES / "figure1_gpu_h200"


def _h200_final(task: str, curve: str) -> dict[str, str]:
    with open(H200 / "figure1_final.csv") as f:
        return next(r for r in csv.DictReader(f) if (r["task"], r["curve"]) == (task, curve))


def _h200_curve(task: str, curve: str) -> dict[int, tuple[float, float, float]]:
    with open(H200 / "figure1_curves.csv") as f:
        return {
            int(r["env_steps"]): (float(r["mean"]), float(r["ci_low"]), float(r["ci_high"]))
            for r in csv.DictReader(f)
            if (r["task"], r["curve"]) == (task, curve)
        }


def _summary_ci(r: dict[str, str], stat: str) -> str:
    """A CI as the run's own summary (figure1_final.csv) printed it: per-seed finals not kept."""
    return f"{num(float(r[stat]))} [{num(float(r[stat + '_lo']))}, {num(float(r[stat + '_hi']))}]"


def _h200_timing() -> list[dict[str, Any]]:
    return [json.loads(ln) for ln in (H200 / "timing.jsonl").read_text().splitlines() if ln.strip()]


def h200_hardware() -> str:
    rows = _h200_timing()
    return recorded([describe(r) for r in rows])


@table
def figure1_h200_timing() -> str:
    lines = [
        "| task | program | wall s (compile incl.) | compile s | train s | hardware (recorded) |",
        "|---|---|---:|---:|---:|---|",
    ]
    for r in _h200_timing():
        n = int(r["seeds_per_count"])
        k = len(str(r["option_counts"]).split("/"))
        lines.append(
            f"| `{r['task']}` (brax port) | {k} option counts x {n} seeds x 500k | {r['wall_s']:.1f} | "
            f"{r['compile_s']:.1f} | {r['train_s']:.1f} | {describe(r)} |"
        )
    q = json.loads((H200 / "quadx_timing.json").read_text())
    p = q["quadx_waypoints_programs"][0]
    dev = (H200 / "device.txt").read_text().split()
    hw = f"{' '.join(dev[2:])}, jax {dev[0]}" if len(dev) >= 3 else NOT_RECORDED
    lines.append(
        f"| QuadX-Waypoints (twin) | {len(q['quadx_waypoints_programs'])} option counts x "
        f"{int(p['runs']) // len(q['quadx_waypoints_programs'])} seeds x 1.5M | "
        f"{q['quadx_waypoints'][0]['wall_seconds']:.1f} | {float(p['compile_seconds']):.1f} | "
        f"{float(p['train_seconds']):.1f} | {hw} |"
    )
    return "\n".join(lines)


@table
def figure1_h200() -> str:
    lines = [
        "| task | options | seeds | final return, mean [95 % CI] | IQM [95 % CI] "
        "| mean at 100k / 250k steps |",
        "|---|---|---|---|---|---|",
    ]
    for task in ("inverted_pendulum", "walker2d"):
        for k, c in (("1", "1 option"), ("2", "2 options"), ("4", "4 options")):
            r, cur = _h200_final(task, c), _h200_curve(task, c)
            lines.append(
                f"| `{task}` | {k} | {r['n']} | {_summary_ci(r, 'mean')} | {_summary_ci(r, 'iqm')} | "
                f"{num(cur[100_000][0], 0)} / {num(cur[250_000][0], 0)} |"
            )
    return "\n".join(lines)


@table
def figure1_h200_quadx() -> str:
    lines = [
        "| options | seeds | final (last 10 %) | IQM (final) | 500k | 1M | 1.5M (last bin) |",
        "|---|---|---|---|---|---|---|",
    ]
    for k, c in (("1", "1 option"), ("2", "2 options")):
        r, cur = _h200_final("quadx_waypoints", c), _h200_curve("quadx_waypoints", c)
        last = max(cur)
        at = [f"{num(cur[s][0])} [{num(cur[s][1])}, {num(cur[s][2])}]" for s in (500_000, 1_000_000, last)]
        lines.append(
            f"| {k} | {r['n']} | {_summary_ci(r, 'mean')} | {_summary_ci(r, 'iqm')} | {' | '.join(at)} |"
        )
    return "\n".join(lines)


def _cells_finals(path: Path) -> dict[str, str]:
    with open(path) as f:
        return {r["cell"]: r["final_return"] for r in csv.DictReader(f) if r["status"] == "done"}


@table
def figure1_h200_walls() -> str:
    """The packed Figure 1's walls (timing.jsonl, overlap/figure1_overlap.jsonl) and how many cells of the
    overlap run ended bit-identical to the sequential run's (each sweep's cells.csv)."""
    seq = {r["task"]: r for r in _h200_timing()}
    ov = {r["task"]: r for r in jsonl(H200 / "overlap" / "figure1_overlap.jsonl")}
    same = []
    for task, name in (("inverted_pendulum", "pendulum"), ("walker2d", "walker")):
        a, b = _cells_finals(H200 / task / "cells.csv"), _cells_finals(H200 / "overlap" / f"cells_{task}.csv")
        same.append(f"{sum(a[c] == b.get(c) for c in a)} of {len(a)} {name} cells")
    return (
        f"The MJX part of Figure 1 at {int(seq['walker2d']['seeds_per_count'])} seeds takes "
        f"{sum(seq[t]['wall_s'] for t in ('inverted_pendulum', 'walker2d')):.0f} s wall with one task "
        "after the "
        f"other, and **{ov['both']['wall_s']:.0f} s** with the two task programs started at once on the "
        "one GPU "
        "(`OUT=DIR bash experiments/gpu/sweep_bench.sh figure1_overlap`: one program compiles on the host "
        "while "
        f"the other trains; {recorded([describe(r) for r in ov.values()])}). The overlap run's final "
        "returns are "
        f"not bit-identical to the sequential run's ({', '.join(same)} equal, as each sweep's `cells.csv` "
        "recorded them)."
    )


@table
def quadx_twin_finding() -> str:
    """Finding (3) on the twin, from the H200 run's summary curves (figure1_curves.csv: mean and CI per bin,
    as the run recorded them) and finals."""
    c1, c2 = _h200_curve("quadx_waypoints", "1 option"), _h200_curve("quadx_waypoints", "2 options")
    f1, f2 = (float(_h200_final("quadx_waypoints", c)["mean"]) for c in ("1 option", "2 options"))

    def first_pos(c: dict[int, tuple[float, float, float]]) -> int:
        return next(s for s in sorted(c) if c[s][0] > 0)

    m, last = 1_000_000, max(c1)
    ov = min(c1[m][2], c2[m][2]) - max(c1[m][1], c2[m][1])
    ovl = min(c1[last][2], c2[last][2]) - max(c1[last][1], c2[last][1])
    lo, hi = sorted([first_pos(c1), first_pos(c2)])
    return (
        "Finding (3), *2 options learn faster than 1 on QuadX-Waypoints*, restated from "
        f"{_h200_final('quadx_waypoints', '1 option')['n']} seeds on the twin (the run's summary curves, "
        "`figure1_curves.csv`): the mean return first turns positive at "
        f"{first_pos(c1) // 1000}k steps with 1 option and {first_pos(c2) // 1000}k with 2"
        f"{' (between ' + str(lo // 1000) + 'k and ' + str(hi // 1000) + 'k)' if lo != hi else ''}; at 1M "
        f"2 options lead ({c2[m][0]:.0f} vs {c1[m][0]:.0f}, CIs [{num(c2[m][1])}, {num(c2[m][2])}] and "
        f"[{num(c1[m][1])}, {num(c1[m][2])}], "
        + (f"overlapping by {ov:.0f} points" if ov > 0 else "not overlapping")
        + f"), and at the last bin ({last / 1e6:g}M) the lead is {c2[last][0] - c1[last][0]:.0f} points "
        + (f"with CIs overlapping by {ovl:.0f}" if ovl > 0 else "with CIs apart")
        + f" (finals, last 10 %: {f2:.1f} vs {f1:.1f}). At 500k: {num(c2[500_000][0], 0)} (2 options) vs "
        f"{num(c1[500_000][0], 0)} (1 option)."
    )


# ---------------------------------------------------------------------- Figures 1 and 2, H100 era

FIGS = RES / "figures_brax_ports"  # the brax-port Figures 1 and 2 (seeds, cells, timing)
FIG2_V5 = RES / "figures" / "figure2"  # the runs Figure 2 keeps beside the v5 rows: SB3, the QuadX twin


def _below(finals: list[float], threshold: float = 900.0) -> str:
    return str(int(np.sum(np.asarray(finals) < threshold)))


@table
def figures_brax_ports() -> str:
    f1, f2 = FIGS / "figure1_seeds.csv", FIGS / "figure2_seeds.csv"
    lines = [
        "| task | agent | seeds | final return, mean [95 % CI] | IQM [95 % CI] | mean at 100k / 200k steps "
        "| seeds ending < 900 | hardware (recorded) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = [
        (
            f1,
            task,
            c,
            f"{c.split()[0]} option{'s' if c[0] != '1' else ''}",
            FIGS / "figure1" / task,
            sweep_hardware(FIGS / "figure1" / task),
        )
        for task in ("inverted_pendulum", "walker2d")
        for c in ("1 option", "2 options", "4 options")
    ]
    for task in ("inverted_pendulum", "walker2d"):
        rows.append(
            (
                f2,
                task,
                "ours: PPO",
                "our PPO (Figure 2)",
                FIGS / "figure2" / task,
                f"{timing_hardware(FIGS / 'figure2_timing.json', task)}; cells: "
                f"{sweep_hardware(FIGS / 'figure2' / task)}",
            )
        )
        sb3 = FIG2_V5 / "sb3" / task
        rows.append(
            (
                f2,
                task,
                "SB3 PPO",
                "SB3 PPO (Figure 2)",
                None,
                recorded(
                    [
                        f"{s.get('env')}, {s.get('device', NOT_RECORDED)}"
                        for s, _ in (cells_of(d)[0] for d in sorted(sb3.glob("seed=*")))
                    ]
                ),
            )
        )
    for path, task, c, label, sweep, hw in rows:
        fin = finals_of(path, task, c)
        pend = task == "inverted_pendulum"
        name = f"`{task}` (brax port)" if sweep is not None else task
        lines.append(
            f"| {name} | {label} | {len(fin)} | {ci(fin)} | {ci(fin, 'iqm')} | "
            f"{num(curve_at(path, task, c, 100_000), 0)} / {num(curve_at(path, task, c, 200_000), 0)} | "
            f"{_below(fin) if pend else ''} | {hw} |"
        )
    return "\n".join(lines)


@table
def figure2_quadx() -> str:
    f2 = FIGS / "figure2_seeds.csv"
    lines = [
        "| task | agent | seeds | final return, mean [95 % CI] | IQM [95 % CI] | mean at 100k / 200k steps "
        "| hardware (recorded) |",
        "|---|---|---|---|---|---|---|",
    ]
    twin = FIG2_V5 / "quadx_waypoints_twin_ppo"
    for c, label, hw in (
        (
            "ours: PPO",
            "our PPO on the twin (Figure 2)",
            f"{timing_hardware(FIGS / 'figure2_timing.json', 'quadx_waypoints')}; run: "
            f"{sweep_hardware(twin)}",
        ),
        ("ours: PPO (PyFlyt)", "our PPO on PyFlyt", sweep_hardware(RES / "quadx_waypoints_ppo")),
    ):
        fin = finals_of(f2, "quadx_waypoints", c)
        lines.append(
            f"| QuadX-Waypoints | {label} | {len(fin)} | {ci(fin)} | {ci(fin, 'iqm')} | "
            f"{num(curve_at(f2, 'quadx_waypoints', c, 100_000), 0)} / "
            f"{num(curve_at(f2, 'quadx_waypoints', c, 200_000), 0)} | {hw} |"
        )
    return "\n".join(lines)


def _waypoints_late(run: Path, window: int = 150_000) -> float:
    """Mean waypoints reached per episode over a one-seed host run's last `window` env steps."""
    rows = _rows_gz(run / "metrics.jsonl.gz")
    total = max(r["env_steps"] for r in rows)
    return float(np.mean([r["episode_num_targets_reached"] for r in rows if r["env_steps"] > total - window]))


def _first_positive(path: Path, task: str, curve: str) -> str:
    _, y = seeds_csv(path)[(task, curve)]
    hit = np.flatnonzero(np.nan_to_num(y[0], nan=-np.inf) > 0)
    return f"{(hit[0] + 1) * stats.BIN_STEPS // 1000}k" if len(hit) else "never"


def _all_at_from(y: np.ndarray, v: float = 1000.0) -> str:
    """The first bin end from which every seed's binned return is >= v to the end ('never')."""
    ok = [i for i in range(y.shape[1]) if np.all(y[:, i:] >= v)]
    return f"{(ok[0] + 1) * stats.BIN_STEPS // 1000}k" if ok else "never"


def _overlap(a: list[float], b: list[float]) -> bool:
    (_, alo, ahi), (_, blo, bhi) = ci_ends(a, "mean", 1), ci_ends(b, "mean", 1)
    return alo <= bhi and blo <= ahi


@table
def paper_findings() -> str:
    """docs/results.md's four findings on brax's ports, every number from figureK_seeds.csv (16 seeds), the
    H200 twin run's summary, the one-seed PyFlyt runs and the ablation."""
    f1, f2 = FIGS / "figure1_seeds.csv", FIGS / "figure2_seeds.csv"
    counts = ("1 option", "2 options", "4 options")
    pend = {c: finals_of(f1, "inverted_pendulum", c) for c in counts}
    walk = {c: finals_of(f1, "walker2d", c) for c in counts}
    first = {c: late_dips_cells(seeds_csv(f1)[("inverted_pendulum", c)][1])[0] for c in counts}
    p4 = pend["4 options"]
    wm = [point(walk[c]) for c in counts]
    w_overlap = all(_overlap(walk[a], walk[b]) for a in counts for b in counts if a < b)
    at100 = [num(curve_at(f1, "walker2d", c, 100_000), 0) for c in counts]
    q1, q2 = (f1, "quadx_waypoints", "1 option"), (f1, "quadx_waypoints", "2 options")
    qf = [finals_of(*q)[0] for q in (q1, q2)]
    ppo_p_seeds, ppo_p = seeds_csv(f2)[("inverted_pendulum", "ours: PPO")]
    ppo_p_fin = finals_of(f2, "inverted_pendulum", "ours: PPO")
    falls = first_falls(ppo_p, ppo_p_seeds)
    fall_txt = "; ".join(
        f"one PPO seed, seed {sd}, falls at {(st + stats.BIN_STEPS) // 1000}k steps, its last bin ≥ 950 "
        "ending at "
        f"{st // 1000}k, and ends at {ppo_p_fin[ppo_p_seeds.index(sd)]:.0f}"
        for sd, st in falls.items()
    )
    sb3_p = seeds_csv(f2)[("inverted_pendulum", "SB3 PPO")][1]
    sb3_p_fin = finals_of(f2, "inverted_pendulum", "SB3 PPO")
    ppo_w = finals_of(f2, "walker2d", "ours: PPO")
    sb3_w = finals_of(f2, "walker2d", "SB3 PPO")
    a = json.loads((ABL / "ablation.json").read_text())
    arow = {r["label"]: r["final"] for r in a["rows"]}
    twin = finals_of(f2, "quadx_waypoints", "ours: PPO")
    _, twin_y = seeds_csv(f2)[("quadx_waypoints", "ours: PPO")]
    twin200 = [float(v) for v in twin_y[:, 200_000 // stats.BIN_STEPS - 1]]
    pyf = finals_of(f2, "quadx_waypoints", "ours: PPO (PyFlyt)")[0]
    sb3_q = finals_of(f2, "quadx_waypoints", "SB3 PPO")[0]
    wp = {k: _waypoints_late(RES / f"quadx_waypoints_{k}") for k in ("ppo", "1opt", "2opt")}
    h200 = [float(_h200_final("quadx_waypoints", c)["mean"]) for c in ("1 option", "2 options")]
    best_first = min(first.values(), key=lambda v: int(v[:-1]))
    ppo_first = late_dips_cells(ppo_p)[0]
    return "\n".join(
        [
            "The numbers behind each finding:",
            "1. *InvertedPendulum: 1 option ≥ 2 options ≫ 4 options; 1 and 2 reach ~1000.* With 16 seeds the "
            f"means are {' / '.join(num(point(pend[c]), 0) for c in counts)} for 1 / 2 / 4 options; 4 "
            "options is "
            f"worse (mean {point(p4):.0f}, {_below(p4)} of {len(p4)} seeds end below 900, slower to learn: "
            f"{curve_at(f1, 'inverted_pendulum', '4 options', 200_000):.0f} vs "
            f"{curve_at(f1, 'inverted_pendulum', '1 option', 200_000):.0f} at 200k steps) but its IQM is "
            f'{point(p4, "iqm"):.0f}, so "much worse" holds for a minority of seeds, not for the typical '
            "one. "
            f"The median seed first reaches ≥ 950 at {' / '.join(first.values())} steps for 1 / 2 / 4 "
            "options.",
            "2. *Walker2d: all option counts near ~200; fewer options learn faster.* All three end at "
            f"{min(wm):.0f}–{max(wm):.0f} with {'overlapping' if w_overlap else 'not all overlapping'} CIs "
            "(a bit "
            "above the paper's ~200; brax's MJX walker is a v4-like port, not gymnasium's v5), and early "
            "learning "
            f"is {' / '.join(at100)} at 100k steps for 1 / 2 / 4 options.",
            "3. *QuadX-Waypoints: 2 options learn faster than 1 early.* With 16 seeds on the twin: see "
            "above. With "
            "the host-stepped PyFlyt runs alone (one seed per option count, 1.5M steps on the CPU; "
            '"QuadX-Waypoints" below): 1 option left the crash regime (return > 0) at '
            f"{_first_positive(*q1)} steps and 2 options at {_first_positive(*q2)}, and they ended at "
            f"{qf[0]:.0f} vs {qf[1]:.0f} (last 10 %). With one seed each the early difference may be seed "
            "luck "
            "either way.",
            "4. *PPO ahead on all three.* Our PPO (`configs/ppo_inverted_pendulum.yaml`, 16 seeds, Figure "
            "2's "
            f"left panel) has its median first ≥ 950 at {ppo_first}, vs {best_first} for the best option "
            "agent, "
            f"but ends no higher (IQM {point(ppo_p_fin, 'iqm'):.0f} against "
            f"{max(point(pend[c], 'iqm') for c in counts):.0f}; {fall_txt}). SB3's PPO (16 seeds, its "
            "defaults, "
            "gymnasium's `InvertedPendulum-v5`) is faster still: median first ≥ 950 at "
            f"{late_dips_cells(sb3_p)[0]} steps, all {len(sb3_p)} seeds at 1000 from the bin ending at "
            f"{_all_at_from(sb3_p)} steps to the end (final {ci(sb3_p_fin)}). On Walker2d (Figure 2's middle "
            f"panel, 16 seeds × 500k, `configs/ppo_walker2d.yaml` at 128 envs × 16 steps) our PPO ends at "
            f"**{ci(ppo_w)}** against {min(wm):.0f}–{max(wm):.0f} for the paper-setting option agents (at "
            "1M steps, "
            f"{point(arow['PPO']):.0f} vs {point(arow['paper OC']):.0f} in the ablation below). SB3's PPO "
            "(16 seeds "
            f"× 500k, its defaults, gymnasium's `Walker2d-v5`, CPU) ends at **{ci(sb3_w)}** (IQM "
            f"{point(sb3_w, 'iqm'):.0f}), {curve_at(f2, 'walker2d', 'SB3 PPO', 200_000):.0f} vs our "
            f"{curve_at(f2, 'walker2d', 'ours: PPO', 200_000):.0f} at 200k steps. On QuadX-Waypoints "
            "(right panel) "
            f"our PPO on the JAX twin, 16 seeds × 1.5M steps, ends at **{ci(twin)}** (IQM "
            f"{point(twin, 'iqm'):.1f}); "
            f"at 200k steps it is at {ci(twin200)}. The host-stepped runs (one seed each, 1.5M steps, "
            "CPU): our "
            f"PPO on PyFlyt ends at **{pyf:.0f}** (last 10 %; "
            f"{curve_at(f2, 'quadx_waypoints', 'ours: PPO (PyFlyt)', 200_000):.0f} "
            f"at 200k) and passes **{wp['ppo']:.1f} of the 4 waypoints per episode** over the last 150k "
            "steps; "
            f"SB3's PPO ends at {sb3_q:.0f}; the paper-setting option agents end at {qf[0]:.0f} / "
            f"{qf[1]:.0f} "
            f"with {wp['1opt']:.2f} / {wp['2opt']:.2f} waypoints per episode. On the twin the option "
            "agents end at "
            f"{h200[0]:.0f} / {h200[1]:.0f} (Figure 1, its run's summary) against PPO's {point(twin):.0f}.",
        ]
    )


def _prog_span(d: dict[str, Any], task: str, key: str) -> str:
    return _span([float(p[key]) for p in d[f"{task}_programs"]], 0)


def _figures_brax_timing() -> list[str]:
    """The 16-seed Figure 1 and Figure 2 on brax's ports: walls and program seconds as the figure script's
    timing files recorded them; SB3 and the host runs from their summary.json."""
    t1 = json.loads((FIGS / "figure1_timing.json").read_text())
    t2 = json.loads((FIGS / "figure2_timing.json").read_text())
    pend = t1["inverted_pendulum"][0]["wall_seconds"]
    w = t1["walker2d"]
    wp = t1["walker2d_programs"]
    sb3 = {
        task: [cells_of(d)[0][0] for d in sorted((FIG2_V5 / "sb3" / task).glob("seed=*"))]
        for task in ("inverted_pendulum", "walker2d", "quadx_waypoints")
    }
    sb3w = sb3["walker2d"]
    q_ours = json.loads((RES / "quadx_waypoints_ppo" / "summary.json").read_text())
    q_sb3 = sb3["quadx_waypoints"][0]
    qp = t2["quadx_waypoints_programs"][0]
    f2 = FIGS / "figure2_seeds.csv"
    return [
        f"Figure 1 (`figure1_timing.json`): InvertedPendulum, {len(t1['inverted_pendulum_programs'])} × "
        f"{t1['inverted_pendulum_programs'][0]['runs']} runs, **{pend:.0f} s** wall (compile "
        f"{_prog_span(t1, 'inverted_pendulum', 'compile_seconds')} s per program, training "
        f"{_prog_span(t1, 'inverted_pendulum', 'train_seconds')} s, in parallel); Walker2d 1 and 2 "
        "options, "
        f"2 × {wp[0]['runs']} runs, **{w[0]['wall_seconds']:.0f} s** (compile "
        f"{_span([float(p['compile_seconds']) for p in wp[:2]], 0)} s, training "
        f"{_span([float(p['train_seconds']) for p in wp[:2]], 0)} s); Walker2d 4 options "
        f"{w[1]['wall_seconds']:.0f} s (compile {float(wp[2]['compile_seconds']):.0f} s, training "
        f"{float(wp[2]['train_seconds']):.0f} s) in a later call. So the MJX part of Figure 1 at 16 "
        "seeds "
        f"takes about {(pend + sum(r['wall_seconds'] for r in w)) / 60:.0f} GPU-minutes.",
        f"Figure 2 (`figure2_timing.json` and each run's `summary.json`): our PPO, Walker2d: "
        f"{t2['walker2d'][0]['ours_wall_seconds']:.0f} s wall, compile "
        f"{float(t2['walker2d_programs'][0]['compile_seconds']):.0f} s, training "
        f"{float(t2['walker2d_programs'][0]['train_seconds']):.0f} s for "
        f"{t2['walker2d_programs'][0]['runs']} "
        f"× 500k steps ({t2['hardware']['walker2d']}); InvertedPendulum: compile "
        f"{float(t2['inverted_pendulum_programs'][0]['compile_seconds']):.0f} s, training "
        f"{float(t2['inverted_pendulum_programs'][0]['train_seconds']):.0f} s "
        f"({t2['hardware']['inverted_pendulum']}); the twin's {qp['runs']} seeds: compile "
        f"{float(qp['compile_seconds']):.0f} s, training {float(qp['train_seconds']):.0f} s "
        f"({t2['hardware']['quadx_waypoints']}). SB3 PPO per seed "
        f"({recorded([str(x['device']) for v in sb3.values() for x in v])}): "
        f"InvertedPendulum {_span([x['steps_per_second'] for x in sb3['inverted_pendulum']], 0)} "
        "steps/s; "
        f"Walker2d {_span([x['steps_per_second'] for x in sb3w], 0)} steps/s, "
        f"{_span([x['train_seconds'] / 60 for x in sb3w], 0)} min per seed. QuadX-Waypoints on PyFlyt, "
        "seed 0, "
        f"{q_ours['env_steps_per_seed'] / 1e6:.1f}M steps: ours {q_ours['train_seconds']:.0f} s "
        f"({q_ours['steps_per_second']:.0f} steps/s; first binned return > 0 at "
        f"{_first_positive(f2, 'quadx_waypoints', 'ours: PPO (PyFlyt)')} steps), SB3's "
        f"{q_sb3['train_seconds']:.0f} s ({q_sb3['steps_per_second']:.0f} steps/s; first binned > 0 at "
        f"{_first_positive(f2, 'quadx_waypoints', 'SB3 PPO')}).",
    ]


@table
def figure1_brax_timing() -> str:
    return _figures_brax_timing()[0]


@table
def figure2_brax_timing() -> str:
    return _figures_brax_timing()[1]


# ------------------------------------------------------------- Figures 1 and 2, full size, v5 tasks
#
# The full-size runs on Gymnasium's v5 tasks land under FIGS_V5 (figures.py's layout: figureK/<task>/
# sweep folders, figure2/sb3/<task>/seed=S/, figureK_seeds.csv from `figures ... --draw-only`). The
# functions below read whatever has finished: a curve appears once figureK_seeds.csv holds it, its
# seeds column says how many of the spec's seeds that is, and its hardware is what its finished cells
# recorded. They take the results folder as an argument (tests/test_results_tables.py runs them on a
# synthetic one); once the data is committed, a doc's marker is hooked up with e.g.
# `TABLES["figure1_v5"] = lambda: figure1_v5(FIGS_V5)`.

FIGS_V5 = RES / "figures"


def _curve_label(k: int) -> str:
    return f"{k} option{'s' if k != 1 else ''}"


def _done_cells(sweep_dir: Path, k: int | None = None) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(summary.json, config.yaml) of a sweep folder's finished cells (of option count k, if given)."""
    return [
        (s, c)
        for s, c in cells_of(sweep_dir)
        if s.get("status", "done") == "done"
        and (k is None or int(c.get("num_options", s.get("num_options", 0))) == k)
    ]


def sweep_command(fig: str, task: str, sweep_dir: Path, kind: str = "") -> str:
    """The `oc-jax sweep` command that gives `sweep_dir`'s cells: the spec figures.py runs for (fig,
    task), plus `--seeds` and `--set KEY=VALUE` wherever the folder's recorded spec (its sweep.yaml)
    differs from that file's."""
    from experiments.paper.figures import spec_path
    from oc_jax.run.sweep_folder import read_spec
    from oc_jax.run.sweep_spec import make_spec

    path = spec_path(fig, task, False, kind)
    cmd = f"oc-jax sweep {path.relative_to(REPO).as_posix()}"
    if not path.is_file() or not (sweep_dir / "sweep.yaml").is_file():
        return cmd
    want, got = make_spec(path), read_spec(sweep_dir)
    extra = []
    if got.seeds != want.seeds:
        first = want.seeds[0] if want.seeds else 0
        contiguous = got.seeds == list(range(first, first + len(got.seeds)))
        extra.append(
            f"--seeds {len(got.seeds)}" if contiguous else f"--seeds {' '.join(map(str, got.seeds))}"
        )
    sets = [
        f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}"
        for k, v in got.base.items()
        if json.dumps(v) != json.dumps(want.base.get(k)) and k != "seed"
    ]
    if sets:
        extra.append("--set " + " ".join(sets))
    return " ".join([cmd, *extra])


def v5_rows(root: Path, fig: str) -> list[dict[str, Any]]:
    """One dict per finished curve of the full-size figure `fig` under root: task (recorded), agent,
    finals (numeric seed order), seeds of the spec, the 100k / 250k means, hardware (recorded) and
    the command that gives the curve."""
    from experiments.paper.figures import TASKS

    path = root / f"{fig}_seeds.csv"
    if not path.is_file():
        return []
    data = seeds_csv(path)
    out = []
    for task in TASKS:
        for (t, curve), (seeds, y) in data.items():
            if t != task:
                continue
            if fig == "figure1" and re.fullmatch(r"\d+ options?", curve):
                k = int(curve.split()[0])
                sweep = root / "figure1" / task
                cells, n_spec = _done_cells(sweep, k), _spec_seeds(sweep)
                agent, cmd = _curve_label(k), sweep_command("figure1", task, sweep)
            elif fig == "figure2" and curve == "ours: PPO":
                sweep = root / "figure2" / task
                cells, n_spec = _done_cells(sweep), _spec_seeds(sweep)
                agent, cmd = "our PPO", sweep_command("figure2", task, sweep, "_ppo")
            elif fig == "figure2" and curve == "SB3 PPO":
                sweep = root / "figure2" / "sb3" / task
                runs = sorted(sweep.glob("seed=*"))
                cells = [(s, c) for d in runs for s, c in cells_of(d) if s.get("status") == "done"]
                n_spec = len(runs) or None
                agent = "SB3 PPO"
                cmd = f"python -m experiments.paper.figures figure2 --no-ours --tasks {task}"
            else:  # e.g. --runs curves "(PyFlyt)": not a sweep of this figure
                continue
            envs = recorded([str(s.get("env") or c.get("env") or NOT_RECORDED) for s, c in cells])
            phys = [
                str(s.get("physics") or c.get("physics"))
                for s, c in cells
                if s.get("physics") or c.get("physics")
            ]
            steps = stats.BIN_STEPS * np.arange(1, y.shape[1] + 1)
            at = {s: float(np.nanmean(y[:, i])) for i, s in enumerate(steps)}
            out.append(
                {
                    "task": f"{envs}, physics {recorded(phys)}" if phys else envs,
                    "agent": agent,
                    "curve": curve,
                    "finals": [float(v) for v in stats.final_returns(y)],
                    "seeds": len(seeds),
                    "of": n_spec,
                    "steps": int(steps[-1]),
                    "at": (at.get(100_000), at.get(250_000)),
                    "hardware": recorded([describe(s) for s, _ in cells]),
                    "command": cmd,
                }
            )
    return out


def _spec_seeds(sweep_dir: Path) -> int | None:
    from oc_jax.run.sweep_folder import read_spec

    return len(read_spec(sweep_dir).seeds) if (sweep_dir / "sweep.yaml").is_file() else None


def _seeds_cell(r: dict[str, Any]) -> str:
    return (
        str(r["seeds"])
        if r["of"] in (None, r["seeds"])
        else f"{r['seeds']} of {r['of']} (the rest unfinished)"
    )


def _steps(n: int) -> str:
    return f"{n / 1e6:g}M" if n >= 1_000_000 else f"{n // 1000}k"


def figure_v5(root: Path, fig: str) -> str:
    """docs/results.md's full-size Figure 1 or Figure 2 table on the v5 tasks."""
    lines = [
        f"| task (recorded) | {'options' if fig == 'figure1' else 'agent'} | seeds × steps | final return, "
        "mean [95 % CI] | IQM [95 % CI] | mean at 100k / 250k steps | hardware (recorded) | command |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in v5_rows(root, fig):
        a, b = (num(v, 0) if v is not None else "–" for v in r["at"])
        lines.append(
            f"| {r['task']} | {r['agent']} | {_seeds_cell(r)} × {_steps(r['steps'])} | {ci(r['finals'])} | "
            f"{ci(r['finals'], 'iqm')} | {a} / {b} | {r['hardware']} | `{r['command']}` |"
        )
    return "\n".join(lines)


def figure1_v5(root: Path = FIGS_V5) -> str:
    return figure_v5(root, "figure1")


def figure2_v5(root: Path = FIGS_V5) -> str:
    return figure_v5(root, "figure2")


def readme_results(root: Path = FIGS_V5) -> str:
    """The README's results table: one row per finished curve of the full-size Figures 1 and 2."""
    lines = [
        "| task (recorded) | agent | final return, mean [95 % CI] | IQM [95 % CI] | seeds × steps "
        "| command | hardware (recorded) |",
        "|---|---|---|---|---|---|---|",
    ]
    for fig in ("figure1", "figure2"):
        for r in v5_rows(root, fig):
            agent = f"Option-Critic + PPO, {r['agent']}" if fig == "figure1" else r["agent"]
            lines.append(
                f"| {r['task']} | {agent} | {ci(r['finals'])} | {ci(r['finals'], 'iqm')} | "
                f"{_seeds_cell(r)} × {_steps(r['steps'])} | `{r['command']}` | {r['hardware']} |"
            )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- Figure 1 --small

SMALL = RES / "figures_small"


@table
def figure1_small() -> str:
    path = SMALL / "figure1_seeds.csv"
    lines = [
        "| task (recorded) | curve | seeds | final return, mean [95 % CI] | hardware (recorded) |",
        "|---|---|---|---|---|",
    ]
    hw = timing_hardware(SMALL / "figure1_timing.json")
    for task, curves in (
        ("inverted_pendulum", ("1 option", "2 options", "4 options")),
        ("walker2d", ("1 option", "2 options", "4 options")),
        ("quadx_waypoints", ("1 option", "2 options")),
    ):
        sweep = SMALL / "figure1" / task
        fins = [finals_of(path, task, c) for c in curves]
        cells = " / ".join(ci(f) for f in fins)
        lines.append(
            f"| {sweep_task(sweep)} | {' / '.join(c.split()[0] for c in curves)} options | "
            f"{recorded([str(len(f)) for f in fins])} | {cells} | {hw}; cells: {sweep_hardware(sweep)} |"
        )
    return "\n".join(lines)


SMALL_MACHINES = (SMALL, RES / "figures_small_xeon")  # the same command on two x86-64 machines


def _order(finals: dict[str, list[float]]) -> str:
    """The curves from best to worst final mean, e.g. '1 > 2 > 4' (option counts)."""
    ranked = sorted(finals, key=lambda c: -float(np.mean(finals[c])))
    return " > ".join(c.split()[0] for c in ranked)


@table
def figure1_small_machines() -> str:
    """`figures figure1 --small` on each machine of SMALL_MACHINES: per task, every curve's final
    mean (2 seeds) and the ordering of the option counts, with the hardware its cells recorded."""
    lines = [
        "| task (recorded) | machine (recorded) | final mean per curve (1 / 2 / 4 options) | ordering |",
        "|---|---|---|---|",
    ]
    for task, curves in (
        ("inverted_pendulum", ("1 option", "2 options", "4 options")),
        ("walker2d", ("1 option", "2 options", "4 options")),
        ("quadx_waypoints", ("1 option", "2 options")),
    ):
        for root in SMALL_MACHINES:
            fins = {c: finals_of(root / "figure1_seeds.csv", task, c) for c in curves}
            cells = " / ".join(num(float(np.mean(f)), 1) for f in fins.values())
            sweep = root / "figure1" / task
            lines.append(f"| {sweep_task(sweep)} | {sweep_hardware(sweep)} | {cells} | {_order(fins)} |")
    return "\n".join(lines)


# ------------------------------------------------------------- one-seed runs: QuadX on PyFlyt, pendulum


def _rows_gz(path: Path) -> list[dict[str, Any]]:
    import gzip

    with gzip.open(path, "rt") as f:
        return [json.loads(ln) for ln in f if ln.strip()]


def _first_step(rows: list[dict[str, Any]], ok: Callable[[float], bool]) -> str:
    """The env steps of the first update whose episode return passes `ok`, as '450k' ('never')."""
    hit = next(
        (r["env_steps"] for r in rows if np.isfinite(r["episode_return"]) and ok(r["episode_return"])), None
    )
    return "never" if hit is None else f"{hit / 1000:.0f}k"


def _final_binned(rows: list[dict[str, Any]]) -> np.ndarray:
    total = max(int(r["env_steps"]) for r in rows)
    _, by = stats.binned_seeds(rows, total)
    return stats.final_returns(np.stack([by[s] for s in sorted(by)]))


@table
def quadx_pyflyt() -> str:
    lines = [
        "| options | env (recorded) | first update with return > 0 | final return (last 10 %, binned) "
        "| eval, 10 episodes (stochastic) | waypoints reached per episode, last 150k | steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in (1, 2):
        d = RES / f"quadx_waypoints_{k}opt"
        s = json.loads((d / "summary.json").read_text())
        rows = _rows_gz(d / "metrics.jsonl.gz")
        total = max(r["env_steps"] for r in rows)
        wp = np.mean([r["episode_num_targets_reached"] for r in rows if r["env_steps"] > total - 150_000])
        ev = [json.loads((d / e / "eval.json").read_text()) for e in ("eval", "eval-det") if (d / e).is_dir()]
        evs = f"{ev[0]['return_mean']:.1f} ± {ev[0]['return_std']:.1f}"
        if len(ev) > 1:
            evs += f" (deterministic {ev[1]['return_mean']:.1f} ± {ev[1]['return_std']:.1f})"
        lines.append(
            f"| {k} | {s['env']} | {_first_step(rows, lambda v: v > 0)} | "
            f"{num(float(_final_binned(rows)[0]))} "
            f"| {evs} | {wp:.3f} | {s['steps_per_second']:.0f} |"
        )
    return "\n".join(lines)


@table
def quadx_pyflyt_runs() -> str:
    """The two PyFlyt runs' cost and versions, as each summary.json recorded them."""
    out, vers = [], []
    for k in (1, 2):
        s = json.loads((RES / f"quadx_waypoints_{k}opt" / "summary.json").read_text())
        h = s.get("host", {})
        vers.append(", ".join(f"{n} {v}" for n, v in (h.get("env_versions") or {}).items() if n != "mujoco"))
        resumed = s.get("resumed_from_update")
        out.append(
            f"{k} option{'s' if k > 1 else ''}: {s['steps_per_second']:.0f} env steps/s over "
            f"{s['train_seconds'] / 60:.0f} min of training"
            + (f" after resuming at update {resumed}" if resumed else "")
            + f", compile {s['compile_seconds']:.0f} s, the learner's updates "
            f"{h.get('update_seconds', 0):.0f} s of it "
            f"({describe(s)})"
        )
    return f"As each run's `summary.json` recorded it ({recorded(vers)}): " + "; ".join(out) + "."


@table
def paper_pendulum_cpu() -> str:
    lines = [
        "| options | env (recorded) | first update with return 1000 (seed 0 / seed 1) | return at 100k steps "
        "| final (per seed) | train time, steps/s (all seeds) | hardware (recorded) |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in (1, 2, 4):
        base = RES / "paper_pendulum_cpu" / f"cpu_paper_pendulum_{k}opt"
        s = json.loads(base.with_name(base.name + "_summary.json").read_text())
        rows = _rows_gz(base.with_name(base.name + "_metrics.jsonl.gz"))
        seeds = sorted({r["seed"] for r in rows})
        per = [[r for r in rows if r["seed"] == sd] for sd in seeds]
        first = " / ".join(_first_step(p, lambda v: v >= 1000) for p in per)
        at = " / ".join(
            num(next(r["episode_return"] for r in p if r["env_steps"] == 100_000), 0) for p in per
        )
        fin = " / ".join(num(s["final_return"][str(sd)], 0) for sd in seeds)
        env = f"`{s['env']}` (brax port)" if s["env"] in BRAX_PORTS else s["env"]
        lines.append(
            f"| {k} | {env} | {first} | {at} | {fin} | {s['train_seconds']:.0f} s, "
            f"{s['steps_per_second'] / 1000:.1f}k/s | {describe(s)} |"
        )
    return "\n".join(lines)


def _eval(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def _pm(e: dict[str, Any], d: int = 0) -> str:
    return f"{num(e['return_mean'], d)} ± {num(e['return_std'], d)}"


@table
def options_pendulum_eval() -> str:
    d = RES / "options_pendulum"
    st, det = (
        _eval(d / "options_pendulum_2opt_eval.json"),
        _eval(d / "options_pendulum_2opt_eval_deterministic.json"),
    )
    o = st["option_stats"]
    return (
        f"Stochastic evaluation ({st['episodes']} episodes, `options_pendulum_2opt_eval.json`): {_pm(st)}; "
        "usage "
        f"{' / '.join(f'{u:.2f}' for u in o['option_usage'])}, β "
        f"{' / '.join(f'{b:.2g}' for b in o['option_beta'])} "
        f"(option 0 / 1), `option_collapse` = {o['option_collapse']:.0f}. Deterministic evaluation: "
        f"**{_pm(det)}** (episodes of {_span(det['lengths'], 0)} steps), because the greedy choice "
        "re-picks the "
        "one-step option 1 at every step and never reaches option 0, the one that balances the pole — a "
        "failure "
        "the return curve alone does not show."
    )


@table
def options_walker2d_50k() -> str:
    d = RES / "options_walker2d"
    s = json.loads((d / "options_walker2d_2opt_50k_summary.json").read_text())
    st = _eval(d / "options_walker2d_2opt_50k_eval.json")
    det = _eval(d / "options_walker2d_2opt_50k_eval_deterministic.json")
    o = st["option_stats"]
    return (
        f"{s['env_steps_per_seed'] // 1000}k steps: compile {s['compile_seconds']:.0f} s and "
        f"{s['steps_per_second']:.0f} env steps/s ({describe(s)}, on a CPU shared with other jobs); final "
        "training "
        f"return {list(s['final_return'].values())[0]:.0f}; evaluation {_pm(st)} stochastic (episodes of "
        f"{_span(st['lengths'], 0)} steps, the walker falls), {_pm(det)} deterministic. Both options are "
        "still "
        f"near-primitive (β {' / '.join(f'{b:.2f}' for b in o['option_beta'])}, mean duration "
        f"{o['option_duration']:.1f} steps, switch rate {o['switch_rate']:.2f})."
    )


@table
def walker2d_tuned_eval() -> str:
    d = RES / "walker2d_2opt_tuned"
    st, det = _eval(d / "eval" / "eval.json"), _eval(d / "eval-det" / "eval.json")
    r, ln = np.asarray(st["returns"]), np.asarray(st["lengths"])
    full = ln >= 1000
    short = ln <= 200
    mid = ~full & ~short
    o = st["option_stats"]
    mids = "; ".join(f"{int(a)} steps ({b:.0f})" for a, b in sorted(zip(ln[mid], r[mid]), reverse=True))
    return (
        f"* Evaluation (stochastic, {st['episodes']} episodes, at {st['checkpoint_env_steps']:,} steps): "
        "return "
        f"{_pm(st)}; {int(full.sum())} of {len(r)} episodes run the full 1000 steps (return "
        f"{_span(list(r[full]), 0)}), {int(short.sum())} fall within {_span(list(ln[short]), 0)} steps "
        "(return "
        f"{_span(list(r[short]), 0)}), the others last {mids}. Deterministic: {_pm(det)} "
        f"({int(np.sum(np.asarray(det['returns']) > 2000))} of {det['episodes']} above 2000).\n"
        f"* The options did not collapse: usage {' / '.join(f'{u:.2f}' for u in o['option_usage'])}, β "
        f"{' / '.join(f'{b:.2f}' for b in o['option_beta'])}, mean duration "
        f"{' / '.join(f'{x:.0f}' for x in o['option_duration_by_option'])} steps, switch rate "
        f"{o['switch_rate']:.2f} per step (the stochastic evaluation's `option_stats`)."
    )


@table
def ppo_pendulum_cpu_text() -> str:
    d = RES / "ppo_pendulum_cpu"
    s = json.loads((d / "cpu_ppo_pendulum_10seeds_summary.json").read_text())
    rows = _rows_gz(d / "cpu_ppo_pendulum_10seeds_metrics.jsonl.gz")
    seeds = sorted({r["seed"] for r in rows})
    first = [
        next(
            (r["env_steps"] for r in rows if r["seed"] == sd and (r["episode_return"] or -np.inf) >= 950),
            None,
        )
        for sd in seeds
    ]
    hit = [f for f in first if f is not None]
    fin = list(s["final_return"].values())
    return (
        f"**{len(hit)} of {len(seeds)} seeds** first reached ≥ 950 (a logged episode return) between "
        f"{min(hit) / 1000:.0f}k and {max(hit) / 1000:.0f}k steps, and the finals are {_span(fin, 0)}. "
        f"{s['steps_per_second'] / 1000:.1f}k steps/s for {len(seeds)} vmapped seeds, compile "
        f"{s['compile_seconds']:.0f} s ({describe(s)}, on a CPU shared with other jobs)."
    )


@table
def learning_check_hopper_text() -> str:
    r = json.loads((RES / "learning_check_hopper" / "result.json").read_text())
    fl = r["first_last_return"]
    first, last = [v[0] for v in fl.values()], [v[1] for v in fl.values()]
    return (
        f"As `result.json` recorded it ({r['machine']}, {r['device']}): compile "
        f"{r['compile_seconds']:,.0f} s and "
        f"{r['steps_per_second']:.0f} env steps/s (the 2-core CPU at a load average of about 15 from other "
        "jobs, noted then and not recorded, so far slower than a quiet machine's). Both seeds learn: the "
        "episode return rises from "
        f"{_span(first, 0)} at the first update to **{'** and **'.join(f'{v:.0f}' for v in last)}** at the "
        "last, the "
        f"seed mean from {np.mean(first):.0f} to {np.mean(last):.0f} (still rising at the end of this "
        "budget)."
    )


# ---------------------------------------------------------------------------------------- ablation

ABL = RES / "ablation_walker2d_h100"


@table
def ablation() -> str:
    a = json.loads((ABL / "ablation.json").read_text())
    names = {
        "PPO": "PPO (`configs/ppo_walker2d.yaml` at 256 × 8)",
        "paper OC": "paper OC (one-step Q_U, ε-greedy, lr 1e-4)",
        "+ GAE(0.95)": "+ GAE(0.95), option-aware",
        "+ obs norm": "+ observation normalisation",
        "+ reward norm": "+ reward scaling",
        "+ adv norm": "+ advantage standardisation",
        "+ value clip": "+ clipped value loss, vf 0.5",
        "+ global clip, anneal": "+ global grad clip, lr annealing (every PPO technique)",
        "+ softmax PoO": "+ softmax policy over options (PPOC) instead of ε-greedy",
    }
    bold = {"PPO", "+ global clip, anneal"}
    lines = [
        f"| row ({a['env']}, {a['seeds']} seeds, {a['device']}, jax {a.get('jax', NOT_RECORDED)}) "
        "| final return, mean [95 % CI] | IQM [95 % CI] |",
        "|---|---|---|",
    ]
    for r in a["rows"]:
        m = ci(r["final"], "mean", 0)
        if r["label"] in bold:
            head, _, rest = m.partition(" ")
            m = f"**{head}** {rest}"
        lines.append(f"| {names.get(r['label'], r['label'])} | {m} | {ci(r['final'], 'iqm', 0)} |")
    return "\n".join(lines)


@table
def ablation_findings() -> str:
    a = json.loads((ABL / "ablation.json").read_text())
    m = {r["label"]: point(r["final"]) for r in a["rows"]}
    labels = [r["label"] for r in a["rows"]]
    prev = {b: labels[i - 1] for i, b in enumerate(labels) if i and b.startswith("+")}
    progs = a.get("programs") or []
    comp = _span([p["compile_s"] for p in progs], 0)
    runs = " + ".join(f"{p['run_s']:.0f}" for p in progs)
    return (
        f"The programs ({len(progs)}, compiled in parallel threads in {comp} s each, then "
        f"{runs} s of training: `ablation.json` `programs`; "
        f'{a["device"]}, jax {a.get("jax", NOT_RECORDED)}). The paper\'s "PPO massively outperformed" gap '
        f"({m['paper OC']:.0f} vs {m['PPO']:.0f} here) is the missing PPO machinery, not options: GAE "
        "multiplies "
        f"the mean final return by {m['+ GAE(0.95)'] / m[prev['+ GAE(0.95)']]:.1f} and reward scaling adds "
        f"{m['+ reward norm'] - m[prev['+ reward norm']]:.0f}; with every PPO technique the 2-option agent "
        "reaches "
        f"{m['+ global clip, anneal']:.0f}, **{100 * m['+ global clip, anneal'] / m['PPO']:.0f} % of our "
        "PPO**."
    )


# ------------------------------------------------------------------------------ options against PPO

OVP, OVP_CPU = RES / "options_vs_ppo", RES / "options_vs_ppo_cpu"


def _agents(folder: Path, task: str) -> dict[str, dict[str, Any]]:
    return json.loads((folder / "options_vs_ppo.json").read_text())[task]["agents"]


def agent_finals(a: dict[str, Any]) -> list[float]:
    """An agent's per-seed finals in numeric seed order."""
    seeds = a.get("seeds") or list(range(len(a["final"])))
    return [f for _, f in sorted(zip(seeds, a["final"]), key=lambda t: seed_key(t[0]))]


def poi(x: list[float], y: list[float]) -> str:
    """P(X > Y) [95 % CI] (options_vs_ppo's definition and bootstrap) at N_RESAMPLES, stable digits."""
    from experiments.studies.options_vs_ppo import poi_ci, probability_of_improvement

    xa, ya = np.asarray(x), np.asarray(y)
    dr = np.array([poi_ci(xa, ya, n_resamples=N_RESAMPLES, seed=r) for r in range(DRAWS)])
    return (
        f"{num(probability_of_improvement(xa, ya), 2)} [{stable_end(dr[:, 0], 2)}, {stable_end(dr[:, 1], 2)}]"
    )


OVP_HEADER = [
    "| task | agent | seeds | final IQM [95 % CI] | IQM / PPO | P(> PPO) [95 % CI] | usage per option "
    "| mean duration | distinct seeds |",
    "|---|---|---|---|---|---|---|---|---|",
]


def _ovp_rows(folder: Path, tasks: list[tuple[str, str]], agents: list[str]) -> list[str]:
    """The comparison's rows of each task of `folder`'s options_vs_ppo.json."""
    return OVP_HEADER + [ln for task, name in tasks for ln in _ovp_task(name, _agents(folder, task), agents)]


def _ovp_task(name: str, ag: dict[str, dict[str, Any]], agents: list[str]) -> list[str]:
    """One task's rows: each of `agents` in `ag` (options_vs_ppo's per-agent results)."""
    lines = []
    ppo = agent_finals(ag["PPO"])
    for agent in agents:
        if agent not in ag:
            continue
        a, fin = ag[agent], agent_finals(ag[agent])
        o = a.get("options") or {}
        if agent == "PPO":
            rest = "– | – | – | – | –"
        else:
            ratio = point(fin, "iqm") / point(ppo, "iqm")
            use = " / ".join(f"{u:.2f}" for u in o["usage"]) if o else "–"
            dur = f"{o['duration']:.0f}" if o else "–"
            dist = f"{o['distinct_seeds']}/{o['seeds']}" if o else "–"
            rest = f"{ratio:.2f} | {poi(fin, ppo)} | {use} | {dur} | {dist}"
        lines.append(f"| {name} | {agent} | {len(fin)} | {ci(fin, 'iqm', 0)} | {rest} |")
    return lines


@table
def options_vs_ppo_brax_ports() -> str:
    return "\n".join(
        _ovp_rows(
            OVP,
            [(t, f"`{t}` (brax port)") for t in ("walker2d", "hopper", "inverted_pendulum")],
            ["PPO", "OC 1", "OC 2", "OC 4"],
        )
    )


@table
def options_vs_ppo_brax_walls() -> str:
    walls = {}
    for task in ("inverted_pendulum", "hopper", "walker2d"):
        walls[task] = json.loads((OVP / f"timing_{task}.json").read_text())
    tot = {t: sum(v["wall_seconds"] for v in w.values()) for t, w in walls.items()}
    oc = walls["walker2d"]["walker2d/oc"]["wall_seconds"]
    return (
        f"Three of the five tasks have run, one task per command on one GPU ({_ovp_hardware()}). Wall times, "
        f"compiles included: {', '.join(f'{t} {v:.0f} s' for t, v in tot.items())} (PPO and option sweeps; "
        "`experiments/results/options_vs_ppo/timing_*.json`). halfcheetah and ant have not run. The option "
        "sweep "
        f"of a task is one padded program for 1, 2 and 4 options (walker2d: {oc:.0f} s of the "
        f"{tot['walker2d']:.0f}); `--no-pack` runs one program per option count instead, so each finishes "
        "and is "
        "kept on its own where one command has a time limit."
    )


@table
def options_vs_ppo_brax_findings() -> str:
    tasks = ("walker2d", "hopper", "inverted_pendulum")
    cells = _target_cells(OVP, list(tasks), ["OC 1", "OC 2", "OC 4"])
    miss = [(a, t) for a in cells for t in tasks if not cells[a][t]["ok"]]
    miss_txt = "; ".join(
        f"{a} misses it on {t}: its interval {cells[a][t]['ci']} lies below PPO's {cells[a][t]['ppo_ci']}"
        for a, t in miss
    )
    ok_all = [a for a in cells if all(cells[a][t]["ok"] for t in tasks)]
    ag = {t: _agents(OVP, t) for t in tasks}
    poi_hi = max(float(ag[t][a]["poi_hi"]) for t in tasks for a in ("OC 1", "OC 2", "OC 4"))
    dist = {t: ag[t]["OC 2"]["options"] for t in tasks}
    durs = [ag[t][a]["options"]["duration"] for t in tasks for a in ("OC 1", "OC 2", "OC 4")]
    p1 = agent_finals(ag["inverted_pendulum"]["OC 1"])
    low = [f for f in p1 if f < 100]
    pp = agent_finals(ag["inverted_pendulum"]["PPO"])
    w = cells["OC 1"]["walker2d"]["ratio"], cells["OC 2"]["walker2d"]["ratio"]
    return "\n".join(
        [
            f"* **CI not below PPO's.** {' and '.join(ok_all)} meet it on all three tasks. "
            + (miss_txt + "." if miss else ""),
            f"* **IQM ≥ 1.1 × PPO on walker2d: {'missed' if max(w) < 1.1 else 'met'}.** The best option "
            "agents "
            f"reach {w[0]:.2f} × (OC 1) and {w[1]:.2f} × (OC 2). "
            + (
                "No agent's P(> PPO) interval lies above 0.5 on any task"
                if all(float(ag[t][a]["poi_lo"]) <= 0.5 for t in tasks for a in ("OC 1", "OC 2", "OC 4"))
                else "Some agent's P(> PPO) interval lies above 0.5"
            )
            + f" (the highest upper end is {poi_hi:.2f}, as the comparison's script recorded it).",
            "* **Options stay distinct: partly.** Over the last 10 % of training, both options of OC 2 are "
            "used "
            "by more than 10 % in "
            + ", ".join(
                f"{dist[t]['distinct_seeds']}/{dist[t]['seeds']} {TASK_SHORT[t]} seeds" for t in tasks
            )
            + f" (walker2d usage {' / '.join(f'{u:.2f}' for u in dist['walker2d']['usage'])} on average). "
            "The mean "
            f"durations are long ({min(durs):.0f}–{max(durs):.0f} steps), so options rarely switch within an "
            "episode: they split episodes, not phases of the gait.",
            f"* **OC 1 on the pendulum:** {len(low)} of {len(p1)} seeds end at a return of "
            f"{_span(low, 0) if low else '–'}, against PPO's lowest seed at {min(pp):.0f}. The IQM hides "
            "them and "
            f"the mean ({point(p1):.0f}) shows them.",
        ]
    )


@table
def options_vs_ppo_v5_cpu() -> str:
    return "\n".join(
        _ovp_rows(
            OVP_CPU,
            [("hopper", "Hopper-v5"), ("walker2d", "Walker2d-v5")],
            ["PPO", "paper OC 2", "OC 2 + remedy"],
        )
    )


REMEDY = RES / "remedy_search"


@table
def remedies() -> str:
    r = json.loads((REMEDY / "remedies.json").read_text())
    tasks = r["tasks"]
    lines = [
        "| setting | IQM / baseline (mean over tasks) | "
        + " | ".join(f"{t}: final IQM / distinct seeds" for t in tasks)
        + " |",
        "|---" * (2 + len(tasks)) + "|",
    ]
    order = sorted(r["settings"], key=lambda k: -r["normalised_iqm"][k])
    for k in order:
        tag = " **(selected)**" if k == r["best"] else " (baseline)" if k == r["baseline"] else ""
        cells = [
            f"{r['settings'][k][t]['final_iqm']:.0f} / {sum(r['settings'][k][t]['distinct'])}/"
            f"{len(r['settings'][k][t]['distinct'])}"
            for t in tasks
        ]
        lines.append(f"| {k}{tag} | {r['normalised_iqm'][k]:.3f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --------------------------------------------------- options.md: the searches, layouts and job walls


@table
def ppo_layouts() -> str:
    """experiments/results/ppo_pendulum/table.json: the 100k-step layout sweeps (16 seeds each)."""
    groups = {g["group"]: g for g in json.loads((RES / "ppo_pendulum" / "table.json").read_text())}
    lines = [
        "| layout (envs × rollout) | init_log_std | seeds × steps | median first ≥ 950 | holds ≥ 950 |",
        "|---|---|---|---|---|",
    ]
    for key, layout, logstd in (
        ("64x32_logstd0_100k", "64 × 32 (Figure 2's layout)", "0"),
        ("8x256_logstd0_100k", "8 × 256 (the config's layout)", "0"),
        ("8x256_logstd-1.0986_100k", "8 × 256", "log(1/3) = −1.0986"),
    ):
        g = groups[key]
        lines.append(
            f"| {layout} | {logstd} | {g['seeds']} × {g['total_steps'] / 1000:.1f}k | "
            f"{g['median_first'] / 1000:.0f}k | {g['holds']}/{g['seeds']} |"
        )
    return "\n".join(lines)


def _setting_label(key: str) -> str:
    """'option_policy=softmax, deliberation_cost=0.0, eta=0.1, option_ent_coef=0.1' -> 'softmax, cost 0,
    η 0.1, option entropy 0.1'."""
    kv = dict(p.split("=", 1) for p in key.split(", "))
    names = {"deliberation_cost": "cost", "eta": "η", "option_ent_coef": "option entropy"}
    parts = [kv.pop("option_policy", "").replace("_", "-")]
    parts += [f"{names.get(k, k)} {float(v):g}" for k, v in kv.items()]
    return ", ".join(p for p in parts if p)


@table
def option_search_top() -> str:
    """The top of search.json by AUC (6 settings, the selected one always), and the worst."""
    d = json.loads((RES / "option_search" / "search.json").read_text())
    task = d["tasks"][0]
    by_auc = sorted(d["settings"], key=lambda k: -d["settings"][k][task]["auc"])
    shown = list(dict.fromkeys([*by_auc[:6], d["best"]]))
    shown = sorted(shown, key=by_auc.index) + [by_auc[-1]]
    lines = ["| setting | AUC | final | seeds keeping options |", "|---|---|---|---|"]
    for k in shown:
        r = d["settings"][k][task]
        tag = " (selected)" if k == d["best"] else " (worst)" if k == by_auc[-1] else ""
        keeps = f"{r['keeps']}/{len(r['seeds'])}"
        lines.append(f"| {_setting_label(k)}{tag} | {r['auc']:.0f} | {r['final']:.0f} | {keeps} |")
    return "\n".join(lines)


@table
def remedy_timing() -> str:
    rows = jsonl(REMEDY / "timing.jsonl")
    lines = [
        "| program | runs | compile s | train s | env steps/s | device |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['program']} | {r['group_size']} | {r['compile_seconds']:.0f} | {r['train_seconds']:.0f} | "
            f"{r['steps_per_second'] / 1000:.1f}k | {describe(r)} |"
        )
    return "\n".join(lines)


def _jobs_log(path: Path) -> dict[str, dict[str, Any]]:
    """jobs.log -> {job: {"cmd", "start", "wall_s", "load_start", "load_end", "cpu"}}."""
    jobs: dict[str, dict[str, Any]] = {}
    job = None
    for ln in path.read_text().splitlines() if path.is_file() else []:
        if ln.startswith("== "):
            job = jobs.setdefault(ln[3:].strip(), {})
        elif job is None:
            continue
        elif ln.startswith("cmd:"):
            job["cmd"] = ln[4:].strip()
        elif ln.startswith("start "):
            job["start"] = ln.split()[1]
            if "Model name:" in ln:
                job["cpu"] = ln.split("Model name:")[1].strip()
        elif ln.startswith("rc "):
            job["wall_s"] = float(ln.split("wall_s")[1])
        elif "load average:" in ln:
            job["load_start" if ln.startswith("uptime-start") else "load_end"] = float(
                ln.split("load average:")[1].split(",")[0]
            )
    return jobs


@table
def options_vs_ppo_cpu_jobs() -> str:
    progs = {p["program"]: p for p in jsonl(OVP_CPU / "programs.jsonl")}
    jobs = _jobs_log(OVP_CPU / "jobs.log")
    names = {"ppo": "PPO", "paper": "paper OC 2", "remedy": "OC 2 + remedy"}
    lines = [
        "| job (task, agent) | wall s | compile s / train s | env steps/s | load average (start → end) "
        "| started (UTC) | CPU (recorded) |",
        "|---|---:|---|---:|---|---|---|",
    ]
    for name, p in progs.items():
        task, agent = name.split("/")
        j = jobs.get(f"ovp_{task}_{agent}", {})
        wall = f"{j['wall_s']:.0f}" if "wall_s" in j else NOT_RECORDED
        load = f"{j['load_start']:.1f} → {j['load_end']:.1f}" if "load_end" in j else NOT_RECORDED
        lines.append(
            f"| {p['env']}, {names.get(agent, agent)} | {wall} | {p['compile_seconds']:.0f} / "
            f"{p['train_seconds']:.0f} | {p['steps_per_second'] / 1000:.1f}k | {load} | "
            f"{j.get('start', NOT_RECORDED)[:16].replace('T', ' ')} | {j.get('cpu', NOT_RECORDED)} |"
        )
    return "\n".join(lines)


@table
def options_vs_ppo_v5_cpu_findings() -> str:
    """The CPU comparison's findings per task, every number from options_vs_ppo_cpu/options_vs_ppo.json
    (and the 49k-step durations from remedy_search/diagnosis.json)."""
    diag = json.loads((REMEDY / "diagnosis.json").read_text())
    out = []
    for task, name in (("hopper", "Hopper-v5"), ("walker2d", "Walker2d-v5")):
        ag = _agents(OVP_CPU, task)
        ppo, paper, rem = (agent_finals(ag[a]) for a in ("PPO", "paper OC 2", "OC 2 + remedy"))
        pci, plo, _ = ci_ends(ppo)
        rci, _, rhi = ci_ends(rem)
        o = ag["OC 2 + remedy"]["options"]
        search = diag[f"{name}-softmax: diversity_coef=0.0, option_ent_floor=0.4"]["late"]["option_duration"]
        below = (
            "every one of its seeds ends below every PPO seed"
            if max(paper) < min(ppo)
            else ("some of its seeds end above a PPO seed")
        )
        curve = ag["paper OC 2"].get("curve", {}).get("mean")
        out += [
            f"On {task}, at 300k steps:",
            f"* **The paper's agent:** final IQM {point(paper, 'iqm'):.0f}, "
            f"{point(paper, 'iqm') / point(ppo, 'iqm'):.2f}× PPO's; {below} (P(> PPO) {poi(paper, ppo)}; "
            f"its best seed ends at {max(paper):.0f}, PPO's worst at {min(ppo):.0f})"
            + (f"; its mean curve peaks at {max(curve):.0f} (`options_vs_ppo.png`)." if curve else "."),
            f"* **The remedy agent:** {point(rem, 'iqm') / point(ppo, 'iqm'):.2f}× PPO's IQM, P(> PPO) "
            f"{poi(rem, ppo)}. Its interval {rci} "
            + (
                f"overlaps PPO's {pci}, so its CI is not below PPO's"
                if rhi >= plo
                else f"lies below PPO's {pci}"
            )
            + ("; its IQM misses 1.0×." if point(rem, "iqm") < point(ppo, "iqm") else "."),
            f"* **Options distinct in {o['distinct_seeds']} of {o['seeds']} seeds** (usage "
            f"{' / '.join(f'{u:.2f}' for u in o['usage'])}); the mean duration, {search:.0f} steps at 49k "
            f"steps in the remedy search, is {o['duration']:.0f} here.",
            "",
        ]
    return "\n".join(out[:-1])


# ------------------------------------------------------- options.md: the collapse diagnostics

DIAG_ROWS = (  # (setting as docs/options.md names it, the diagnosis group's program and keys, phases, tasks)
    (
        "baseline",
        "softmax: diversity_coef=0.0, option_ent_floor=0.0",
        ("early", "late"),
        ("Hopper-v5", "Walker2d-v5"),
    ),
    ("diversity 0.05", "softmax: diversity_coef=0.05, option_ent_floor=0.0", ("late",), ("Hopper-v5",)),
    (
        "diversity 0.05 + floor 0.4",
        "softmax: diversity_coef=0.05, option_ent_floor=0.4",
        ("late",),
        ("Hopper-v5",),
    ),
    ("interest functions", "interest: diversity_coef=0.0", ("late",), ("Hopper-v5", "Walker2d-v5")),
    (
        "floor 0.4",
        "softmax: diversity_coef=0.0, option_ent_floor=0.4",
        ("late",),
        ("Hopper-v5", "Walker2d-v5"),
    ),
)


def _pair(v: list[float], d: int) -> str:
    return " / ".join(num(x, d) for x in v)


@table
def collapse_diagnostics() -> str:
    """remedy_search/diagnosis.json (`option_search diagnose`): per task and setting, the early and late
    means over seeds of the options ranked by sample share; β is the mean over the three value regions."""
    d = json.loads((REMEDY / "diagnosis.json").read_text())
    lines = [
        "| task | setting | seeds | phase | sample share (rank 0 / 1) | Q(s′,ω) − V(s′) + η (0 / 1) "
        "| β (0 / 1) | mean duration | π_Ω entropy | Q_Ω gap |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in ("Hopper-v5", "Walker2d-v5"):
        for label, key, phases, on in DIAG_ROWS:
            g = d.get(f"{task}-{key}")
            if g is None or task not in on:
                continue
            for ph in phases:
                r = g[ph]
                beta = [float(np.mean(b)) for b in r["beta_by_region"]]
                lines.append(
                    f"| {task} | {label} | {g['seeds']} | {ph} | {_pair(r['sample_share_by_option'], 2)} | "
                    f"{_pair(r['term_adv_by_option'], 3)} | {_pair(beta, 2)} | {num(r['option_duration'])} | "
                    f"{num(r['option_entropy'], 2)} | {num(r['q_gap'], 2)} |"
                )
    return "\n".join(lines)


@table
def remedy_choice() -> str:
    r = json.loads((REMEDY / "remedies.json").read_text())
    b, base, tasks = r["best"], r["baseline"], r["tasks"]
    st = r["settings"]
    ratio = {t: st[b][t]["final_iqm"] / st[base][t]["final_iqm"] for t in tasks}
    dist = {k: {t: (sum(st[k][t]["distinct"]), len(st[k][t]["distinct"])) for t in tasks} for k in (b, base)}
    up = [t for t in tasks if ratio[t] >= 1]
    down = [t for t in tasks if ratio[t] < 1]
    out = (
        f"By the rule, {'only ' if len(r['eligible']) == 1 else ''}{', '.join(r['eligible'])} "
        f"{'is' if len(r['eligible']) == 1 else 'are'} eligible: distinct options in ≥ 3 of 4 seeds on "
        "both tasks ("
        + ", ".join(f"{dist[b][t][0]}/{dist[b][t][1]} on {t}" for t in tasks)
        + f"). The selected setting ({b}; `best` in `remedies.json`, which the comparison below and "
        "`experiments/gpu/options.sh` read) has a normalised IQM of "
        f"{r['normalised_iqm'][b]:.2f}× the baseline's, averaged over the two tasks. "
    )
    if up:
        out += "The gain is " + ", ".join(f"{t}'s ({ratio[t]:.2f}×)" for t in up)
    if down:
        out += "; on " + ", ".join(
            f"{t} its final IQM, {st[b][t]['final_iqm']:.0f}, is below the baseline's, "
            f"{st[base][t]['final_iqm']:.0f} ({ratio[t]:.2f}×), but the baseline keeps distinct options in "
            f"{dist[base][t][0]} of {dist[base][t][1]} seeds only, the floor in {dist[b][t][0]}"
            for t in down
        )
    return out + "."


@table
def ovp_cpu_diagnosis() -> str:
    d = json.loads((OVP_CPU / "diagnosis.json").read_text())
    rem = {t: d[f"{t}-remedy: num_options=2"]["late"] for t in ("hopper", "walker2d")}
    pap = {t: d[f"{t}-paper: base"]["late"] for t in ("hopper", "walker2d")}

    def beta(x: dict[str, Any]) -> list[float]:
        return [float(np.mean(b)) for b in x["beta_by_region"]]

    def pair(v: list[float], d: int = 2) -> str:
        return " / ".join(num(x, d) for x in v)

    gap = [rem[t]["term_adv_by_option"][0] - rem[t]["term_adv_by_option"][1] for t in rem]
    reg = max(max(x["beta_by_region"][0]) for x in rem.values())
    hp = pap["hopper"]
    return (
        "Over the last 20 % of updates the floor does what it is built for: π_Ω's entropy is "
        f"{rem['hopper']['option_entropy']:.2f} (hopper) and {rem['walker2d']['option_entropy']:.2f} "
        "(walker2d), "
        "near ln 2, and both options' termination advantages stay "
        + ("positive" if all(min(x["term_adv_by_option"]) > 0 for x in rem.values()) else "mixed")
        + f" (hopper {pair(rem['hopper']['term_adv_by_option'])}, walker2d "
        f"{pair(rem['walker2d']['term_adv_by_option'])}). But the more used option's termination advantage "
        "is the "
        f"larger by {_span(gap)}, its β falls to {beta(rem['hopper'])[0]:.2f} (hopper) and "
        f"{beta(rem['walker2d'])[0]:.2f} (walker2d), at most {reg:.3f} in any value region, against "
        f"{beta(rem['hopper'])[1]:.2f} and {beta(rem['walker2d'])[1]:.2f} for the less used one, and the "
        "mean "
        f"durations reach {rem['hopper']['option_duration']:.0f} and "
        f"{rem['walker2d']['option_duration']:.0f} steps. "
        "An option that almost never terminates almost never hands the choice back, so the floor, which "
        "acts only "
        "at the re-choices, has little left to act on: the sample share is "
        f"{pair(rem['hopper']['sample_share_by_option'])} (hopper) and "
        f"{pair(rem['walker2d']['sample_share_by_option'])} (walker2d). The paper's agent (ε-greedy, no "
        f"normalisers) shows the unnormalised scale of its critic: Q_Ω gaps of {hp['q_gap']:.1f} (hopper) "
        "and "
        f"{pap['walker2d']['q_gap']:.1f} (walker2d) late, and on hopper a less used option whose termination "
        f"advantage is {num(hp['term_adv_by_option'][1])} and β {beta(hp)[1]:.2f}."
    )


# ----------------------------------------------------------- options.md: the option search's programs

OPTION_SEARCH = RES / "option_search"


def _program_of(cells_csv: Path) -> dict[str, str]:
    """A sweep's cells.csv -> its (one) program's row: every cell of one group shares these fields."""
    with open(cells_csv) as f:
        return next(csv.DictReader(f))


@table
def option_search_programs() -> str:
    """The option search's two programs, as their cells.csv recorded them (no machine is recorded)."""
    out = []
    for pol, name in (("epsilon_greedy", "epsilon-greedy"), ("softmax", "softmax")):
        r = _program_of(OPTION_SEARCH / f"inverted_pendulum-{pol}" / "cells.csv")
        out.append(
            f"the {name} program compiled in {float(r['compile_seconds']):.0f} s and trained its "
            f"{r['group_size']} runs ({int(r['env_steps']):,} env steps each) in "
            f"{float(r['train_seconds']):.0f} s, {float(r['steps_per_second']) / 1000:.1f}k env steps/s"
        )
    return (
        "Each program's compile and train seconds, as its `cells.csv` "
        f"(`experiments/results/option_search/`) recorded them: {out[0]}; {out[1]}. The files record no "
        "machine or load; both ran on the shared 2-core CPU, the first under heavy load."
    )


def _search_settings() -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    d = json.loads((OPTION_SEARCH / "search.json").read_text())
    task = d["tasks"][0]
    return d, {k: v[task] for k, v in d["settings"].items()}


@table
def option_search_result() -> str:
    """The search's outcome in words, from search.json (AUC, final and keeping count per setting)."""
    d, st = _search_settings()
    best = st[d["best"]]
    top = max(v["auc"] for v in st.values())
    keep_all = [k for k, v in st.items() if v["keeps_all"]]
    cost = [v["auc"] for k, v in st.items() if "deliberation_cost=0.1" in k and "eta=0.01" in k]
    below = sorted(v["final"] for v in st.values() if v["final"] < 1000)
    n = len(best["seeds"])
    return (
        f"{'Only one setting' if len(keep_all) == 1 else f'{len(keep_all)} settings'} kept its options in "
        "all "
        f"{n} seeds, so the rule selects {_setting_label(d['best'])}. Its AUC, {best['auc']:.0f}, is within "
        f"{100 * (1 - best['auc'] / top):.1f} % of the best setting's ({top:.0f}). A deliberation cost of "
        "0.1 hurts "
        f"(AUC {_span(cost, 0)} at η 0.01). The pendulum cannot tell these settings apart on return: every "
        f"setting but {len(below)} ends at 1000 (the {len(below)}: {below[0]:.0f} to {below[-1]:.0f})."
    )


@table
def option_search_validation() -> str:
    d, st = _search_settings()
    best = st[d["best"]]
    v = OPTION_SEARCH / "validate_seeds100-103"
    with open(v / "cells.csv") as f:
        cells = list(csv.DictReader(f))
    row = next(ln for ln in (v / "search.md").read_text().splitlines() if "(selected)" in ln)
    auc, _, keeps = (x.strip() for x in row.rstrip("|").split("|")[-1].split(" / "))
    fins = [float(c["final_return"]) for c in cells]
    seeds = [c["seed"] for c in cells]
    return (
        f"**Validation on fresh seeds.** We ran the selected setting with 2 options and "
        f"{int(cells[0]['env_steps']) // 1000}k steps on seeds {seeds[0]}–{seeds[-1]}, which were not used "
        "to "
        "select it (`experiments/results/option_search/validate_seeds100-103/`): AUC "
        f"{auc} and final {_span(fins, 0)} in all {len(fins)} seeds, against {best['auc']:.0f} / "
        f"{best['final']:.0f} in the search; the options stayed distinct in {keeps.split('/')[0]} of the "
        f"{keeps.split('/')[1]} seeds."
    )


# ------------------------------------------------------- options.md: the targets, against the runs


def ci_ends(finals: list[float], stat: str = "iqm", d: int = 0) -> tuple[str, float, float]:
    """('[lo, hi]' as `ci` prints it, lo, hi): the ends are the medians of the DRAWS resample seeds."""
    dr = _draws(tuple(float(v) for v in finals), stat)
    lo, hi = float(np.median(dr[:, 0])), float(np.median(dr[:, 1]))
    return f"[{stable_end(dr[:, 0], d)}, {stable_end(dr[:, 1], d)}]", lo, hi


def _target_cells(folder: Path, tasks: list[str], agents: list[str]) -> dict[str, dict[str, Any]]:
    """Per agent: per task its IQM CI, PPO's, whether its CI is not below PPO's (its upper end >= PPO's
    lower), its IQM / PPO's, its P(> PPO) point and its distinct seeds."""
    from experiments.studies.options_vs_ppo import probability_of_improvement

    out: dict[str, dict[str, Any]] = {}
    for task in tasks:
        ag = _agents(folder, task)
        ppo = agent_finals(ag["PPO"])
        pci, plo, _ = ci_ends(ppo)
        for a in agents:
            if a not in ag:
                continue
            fin = agent_finals(ag[a])
            aci, _, ahi = ci_ends(fin)
            o = ag[a].get("options") or {}
            out.setdefault(a, {})[task] = {
                "ci": aci,
                "ppo_ci": pci,
                "ok": ahi >= plo,
                "ratio": point(fin, "iqm") / point(ppo, "iqm"),
                "poi": float(probability_of_improvement(np.asarray(fin), np.asarray(ppo))),
                "distinct": (o.get("distinct_seeds"), o.get("seeds")),
            }
    return out


TASK_SHORT = {"walker2d": "walker2d", "hopper": "hopper", "inverted_pendulum": "pendulum"}


@table
def option_targets() -> str:
    gpu_tasks = ["walker2d", "hopper", "inverted_pendulum"]
    gpu = _target_cells(OVP, gpu_tasks, ["OC 1", "OC 2", "OC 4"])
    cpu = _target_cells(OVP_CPU, ["hopper", "walker2d"], ["OC 2 + remedy", "paper OC 2"])
    n_gpu = len(next(iter(_agents(OVP, "walker2d").values()))["final"])
    n_cpu = len(next(iter(_agents(OVP_CPU, "walker2d").values()))["final"])

    def ci_row(cells: dict[str, dict[str, Any]], agent: str) -> str:
        c = cells[agent]
        ok = sum(v["ok"] for v in c.values())
        per = ", ".join(f"{TASK_SHORT[t]} {v['ci']} vs {v['ppo_ci']}" for t, v in c.items())
        return f"{agent}: {ok} of {len(c)} ({per})"

    def ratio_row(cells: dict[str, dict[str, Any]], agent: str) -> str:
        c = cells[agent]
        return f"{agent}: " + ", ".join(
            f"{TASK_SHORT[t]} {c[t]['ratio']:.2f}×" for t in ("walker2d", "hopper") if t in c
        )

    def distinct_row(cells: dict[str, dict[str, Any]], agent: str) -> str:
        c = cells[agent]
        return f"{agent}: " + ", ".join(
            f"{TASK_SHORT[t]} {v['distinct'][0]}/{v['distinct'][1]}" for t, v in c.items()
        )

    multi = [(cells, a) for cells, names in ((gpu, ["OC 2", "OC 4"]), (cpu, list(cpu))) for a in names]
    best = max(
        (cells[a][t]["ratio"] for cells, a in multi for t in ("walker2d", "hopper") if t in cells[a]),
        default=float("nan"),
    )
    best_poi = max(cells[a][t]["poi"] for cells, a in multi for t in ("walker2d", "hopper") if t in cells[a])
    every_ok = all(v["ok"] for cells, a in ((gpu, "OC 2"), (cpu, "OC 2 + remedy")) for v in cells[a].values())
    share = [
        cells[a][t]["distinct"][0] / cells[a][t]["distinct"][1]
        for cells, a in multi
        for t in ("walker2d", "hopper")
        if t in cells[a]
    ]
    lines = [
        f"| target | H100 (brax ports, {n_gpu} seeds × 1M) | 2-core CPU (v5 tasks, {n_cpu} seeds × 300k) "
        "| verdict |",
        "|---|---|---|---|",
        f"| IQM CI not below PPO's on ≥ 4 of 5 tasks | {'; '.join(ci_row(gpu, a) for a in gpu)} | "
        f"{'; '.join(ci_row(cpu, a) for a in cpu)} | open: halfcheetah and ant never ran; "
        + (
            "on every task that ran the best option agent's CI overlaps PPO's |"
            if every_ok
            else "a best option agent's CI lies below PPO's on a task that ran |"
        ),
        f"| IQM ≥ 1.0× PPO on walker2d and hopper | {'; '.join(ratio_row(gpu, a) for a in gpu)} | "
        f"{'; '.join(ratio_row(cpu, a) for a in cpu)} | "
        + (
            f"missed: no agent with ≥ 2 options reaches 1.0× on either task (at most {best:.2f}×); their "
            f"P(> PPO) there is ≤ {best_poi:.2f} |"
            if best < 1.0
            else f"met by an agent with ≥ 2 options ({best:.2f}×) |"
        ),
        "| distinct options in ≥ 12/16 seeds | "
        f"{'; '.join(distinct_row(gpu, a) for a in gpu if a != 'OC 1')} | "
        f"{'; '.join(distinct_row(cpu, a) for a in cpu)} | "
        + (
            f"missed on walker2d and hopper (every agent with ≥ 2 options: {100 * min(share):.0f} % to "
            f"{100 * max(share):.0f} % of the seeds, the target 75 %) |"
            if max(share) < 0.75
            else "met on some of walker2d and hopper |"
        ),
    ]
    return "\n".join(lines)


# ------------------------------------------------------------------ PPO's late dips (Figure 2 left)


def late_dips_cells(y: np.ndarray, threshold: float = 950.0) -> list[str]:
    """Binned returns [seeds, bins] -> median first bin >= threshold, seeds holding from their first
    crossing, seeds >= threshold over the whole second half, finals >= threshold, final IQM, worst
    final (docs/options.md defines each)."""
    steps = stats.BIN_STEPS * np.arange(1, y.shape[1] + 1)
    first, holds = [], 0
    for row in y:
        ok = np.flatnonzero(np.nan_to_num(row, nan=-np.inf) >= threshold)
        first.append(steps[ok[0]] if len(ok) else np.inf)
        holds += int(len(ok) > 0 and np.all(row[ok[0] :] >= threshold))
    late = int(np.all(y[:, y.shape[1] // 2 :] >= threshold, axis=1).sum())
    fin = stats.final_returns(y)
    n = len(y)
    return [
        f"{np.median(first) / 1000:.0f}k",
        f"{holds}/{n}",
        f"{late}/{n}",
        f"{int((fin >= threshold).sum())}/{n}",
        f"{float(stats.iqm(fin)):.1f}",
        f"{fin.min():.1f}",
    ]


def first_falls(y: np.ndarray, seeds: list[str], threshold: float = 950.0) -> dict[str, int]:
    """{seed: env steps of the last bin >= threshold before it stays below} for seeds that end below."""
    fin = stats.final_returns(y)
    out = {}
    for s, row, f in zip(seeds, y, fin):
        if f < threshold:
            ok = np.flatnonzero(np.nan_to_num(row, nan=-np.inf) >= threshold)
            if len(ok):
                out[s] = int(stats.BIN_STEPS * (ok[-1] + 1))
    return out


@table
def late_dips() -> str:
    f2 = FIGS / "figure2_seeds.csv"
    ours, sb3 = (
        seeds_csv(f2)[("inverted_pendulum", "ours: PPO")],
        seeds_csv(f2)[("inverted_pendulum", "SB3 PPO")],
    )
    config = _ppo_pendulum_group("8x256_logstd-1.0986_500k_config")
    lines = [
        "| run | median first ≥ 950 | holds ≥ 950 | late ≥ 950 | final ≥ 950 | final IQM "
        "| worst seed's final |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, y in (
        ("Figure 2 (`inverted_pendulum` brax port, 64 × 32, init_log_std −1.0986)", ours[1]),
        ("brax port at the config's layout (8 × 256, init_log_std −1.0986; `ppo_pendulum/`)", config),
        ("SB3 PPO, InvertedPendulum-v5 (Figure 2)", sb3[1]),
    ):
        lines.append(f"| {label} | " + " | ".join(late_dips_cells(y)) + " |")
    return "\n".join(lines)


def _ppo_pendulum_group(name: str) -> np.ndarray:
    """experiments/results/ppo_pendulum/NAME.jsonl.gz rows -> binned returns [seeds, bins]."""
    import gzip

    rows = [json.loads(ln) for ln in gzip.open(RES / "ppo_pendulum" / f"{name}.jsonl.gz", "rt") if ln.strip()]
    total = max(int(r["env_steps"]) for r in rows)
    _, by = stats.binned_seeds(rows, total)
    return np.stack([by[s] for s in sorted(by)])


# ----------------------------------------------------------------- benchmarks.md: the engines
#
# experiments/results/engines/engines_cpu.jsonl holds every row `python -m experiments.bench engines`
# wrote (each with its `date`, `cpu`, `cores`, `jax` and `note`). A run of a part is the rows up to
# and including the part's ratio row; the tables print the runs the bench made with nothing else
# running (note "idle: ...") and, for the raw stepping, also the runs it made beside other jobs.

ENGINES = RES / "engines"


def _engine_runs(part: str, idle_only: bool = True) -> list[list[dict[str, Any]]]:
    """The rows of each run of `part` (closed by its ratio row, or a ceiling row right after it)."""
    runs: list[list[dict[str, Any]]] = []
    cur: list[dict[str, Any]] = []
    for r in jsonl(ENGINES / "engines_cpu.jsonl"):
        if r.get("part") != part:
            continue
        if "ceiling" in r and runs and not cur:
            runs[-1].append(r)
            continue
        cur.append(r)
        if "ratio" in r:
            runs.append(cur)
            cur = []
    return [run for run in runs if not idle_only or str(run[0].get("note", "")).startswith("idle")]


def _hhmm(r: dict[str, Any]) -> str:
    return str(r.get("date", ""))[11:16] or NOT_RECORDED


def _when(r: dict[str, Any]) -> str:
    """A row's recorded date and time (UTC), 'YYYY-MM-DD HH:MM'."""
    return f"{str(r.get('date', ''))[:10]} {_hhmm(r)}"


def _engines_machine(rows: list[dict[str, Any]]) -> str:
    return recorded(
        [
            f"{r.get('cpu', NOT_RECORDED)} CPU ({r.get('cores', '?')} cores), "
            f"jax {r.get('jax', NOT_RECORDED)}"
            for r in rows
        ]
    )


def _k(v: float) -> str:
    return f"{v:,.0f}"


@table
def engines_raw() -> str:
    names = {
        "native_1thread": "native, 1 thread",
        "native_threads": "native, thread pool ({threads} threads)",
        "native_seeds_threads": "native, {seeds} vmapped seeds x {envs} envs in one callback, "
        "{threads} threads",
        "mjx": "mjx",
    }
    lines = [
        "| run (UTC) | machine | engine | envs | env steps/s | compile s | over MJX (same run) |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for run in _engine_runs("raw", idle_only=False):
        ratio = run[-1]
        when = f"{_when(run[0])}, " + (
            "idle" if str(run[0].get("note", "")).startswith("idle") else "other jobs beside"
        )
        for r in run[:-1]:
            over = ratio.get(f"{r['row']}_over_mjx")
            lines.append(
                f"| {when} | {_engines_machine([r])} | {names[r['row']].format(**r)} | "
                f"{r['seeds'] * r['envs']} | "
                f"{_k(r['env_steps_per_s'])} | {r['compile_s']:.1f} | {f'{over:.1f}x' if over else ''} |"
            )
    return "\n".join(lines)


@table
def engines_threads() -> str:
    rows = [
        r
        for r in jsonl(ENGINES / "engines_cpu.jsonl")
        if r.get("part") == "threads" and str(r.get("note", "")).startswith("idle")
    ]
    lines = [
        "| run (UTC) | envs | 1 thread: env steps/s | 2 threads: env steps/s | 2 threads / 1 |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {_when(r)} | {r['envs']} | {_k(r['callback_env_steps_per_s_1thread'])} | "
            f"{_k(r['callback_env_steps_per_s_2threads'])} | {r['threads_over_1']:.2f}x |"
        )
    return "\n".join(lines)


def _train_cell(r: dict[str, Any] | None, compile_: bool = True) -> str:
    if r is None:
        return ""
    head = f"{r['compile_s']:.1f} / " if compile_ else ""
    return f"{head}{r['train_s']:.2f} / {_k(r['env_steps_per_s'])}"


@table
def engines_train() -> str:
    lines = [
        "| run (UTC, first row) | paths | native: compile s / train s / env steps/s "
        "| mjx: compile s / train s "
        "/ env steps/s | host `gym:Walker2d-v5`: train s / env steps/s | native / mjx | native / host "
        "| ceiling native / host |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in _engine_runs("train"):
        by = {r["path"]: r for r in run if "path" in r}
        ratio = next(r for r in run if "ratio" in r)
        ceil = next((r for r in run if "ceiling" in r), None)
        nm, nh = ratio.get("native_over_mjx"), ratio.get("native_over_host")
        host = f"{nh:.2f}x" if nh else ""
        if ratio.get("native_over_host_async"):
            host += f" (async host: {ratio['native_over_host_async']:.2f}x)"
        c = ""
        if ceil:
            c = f"{ceil['native_ceiling_over_host']:.2f}x"
            if "callback_handover_s" not in ceil:
                c += " (C engine + update only)"
        lines.append(
            f"| {_when(run[0])} | {' '.join(by)} | {_train_cell(by.get('native'))} | "
            f"{_train_cell(by.get('mjx'))} | {_train_cell(by.get('host'), False)} | "
            f"{f'{nm:.2f}x' if nm else ''} | {host} | {c} |"
        )
    return "\n".join(lines)


@table
def engines_ceiling() -> str:
    lines = [
        "| run (UTC) | C engine's step and reset s | callback hand-over s | policy and loop s "
        "| update s (the host run's) | floor s | host train s | ceiling | load average |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for run in _engine_runs("train"):
        c = next((r for r in run if "ceiling" in r and "callback_handover_s" in r), None)
        if c:
            lines.append(
                f"| {_when(c)} | {c['native_engine_s']:.2f} | {c['callback_handover_s']:.2f} | "
                f"{c['probe_env_rollouts_s']:.2f} | {c['host_update_s']:.2f} | {c['native_floor_s']:.2f} | "
                f"{c['host_train_s']:.2f} | **{c['native_ceiling_over_host']:.2f}x** | "
                f"{c['load_average']:.1f} |"
            )
    return "\n".join(lines)


@table
def engines_rollout() -> str:
    lines = [
        "| run (UTC) | rollout s | inside the step callbacks s | inside the resets s | outside them s "
        "| probe env's rollout s | trivial callback ms | load average |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in jsonl(ENGINES / "engines_cpu.jsonl"):
        if r.get("part") == "rollout":
            lines.append(
                f"| {_when(r)} | {r['rollout_s']:.2f} | {r['step_callbacks_s']:.2f} | "
                f"{r['reset_callbacks_s']:.2f} | {r['outside_callbacks_s']:.2f} | "
                f"{r['probe_env_rollout_s']:.2f} | "
                f"{r['trivial_callback_ms']:.2f} | {r['load_average']:.1f} |"
            )
    return "\n".join(lines)


@table
def engines_default() -> str:
    lines = [
        "| run (UTC) | conditions | compile s | train s | env steps/s | final return |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in jsonl(ENGINES / "engines_cpu.jsonl"):
        if r.get("part") == "default":
            idle = str(r.get("note", "")).startswith("idle")
            fin = " / ".join(num(v) for v in r["final_return"].values())
            lines.append(
                f"| {_when(r)} | {'idle' if idle else 'other jobs beside'} | {r['compile_s']:.1f} | "
                f"{r['train_s']:.1f} | {_k(r['env_steps_per_s'])} | {fin} |"
            )
    return "\n".join(lines)


# --------------------------------------------------------- benchmarks.md: peers, host, GPU batch

PEERS = RES / "bench_peers_cpu"
TARGETS = {"oc": 0.9, "ppo": 1.0}  # ours / brax PPO at equal updates (benchmarks.md's targets)


def _bench_rows(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    d = json.loads(path.read_text())
    return d["meta"], d["rows"]


def _agent(r: dict[str, Any]) -> str:
    if r["algo"] == "ppo":
        return "our PPO (`algo: ppo`)"
    return f"{r['num_options']} option{'s' if r['num_options'] != 1 else ''}"


def _bench_meta(meta: dict[str, Any]) -> str:
    where = meta.get("device_kind") or meta.get("device") or NOT_RECORDED
    where = f"CPU, {meta['host_cpus']} cores" if where == "cpu" and meta.get("host_cpus") else where
    libs = ", ".join(f"{k} {meta[k]}" for k in ("jax", "brax") if meta.get(k))
    return f"{where}, {libs}, {str(meta.get('date', NOT_RECORDED))[:10]}"


def _ksps(v: float | None) -> str:
    return "" if v is None else f"{v / 1000:.1f}k"


def peers_table(files: list[str], sb3: bool = False, target: bool = False) -> str:
    metas, rows = [], []
    for f in files:
        m, rs = _bench_rows(PEERS / f)
        metas.append(_bench_meta(m))
        rows += rs
    head = (
        f"| envs ({recorded(metas)}) | agent | ours steps/s | ceiling (our wrapped env stepped) | brax PPO "
        "| ours / brax |"
    )
    sep = "|---:|---|---:|---:|---:|---:|"
    if sb3:
        head, sep = head + " SB3 PPO (1 env) | ours / SB3 |", sep + "---:|---:|"
    if target:
        head, sep = head + " target |", sep + "---|"
    lines = [head, sep]
    for r in rows:
        ratio = r["train_sps"] / r["brax_sps"]
        cells = [
            str(r["num_envs"]),
            _agent(r),
            _ksps(r["train_sps"]),
            _ksps(r["ceiling_sps"]),
            _ksps(r["brax_sps"]),
            f"{ratio:.2f}",
        ]
        if sb3:
            cells += (
                [f"{r['sb3_sps']:.0f}", f"{r['train_sps'] / r['sb3_sps']:.1f}"]
                if "sb3_sps" in r
                else ["", ""]
            )
        if target:
            t = TARGETS.get(r["algo"]) if r["algo"] == "ppo" or r["num_options"] == 2 else None
            cells.append("" if t is None else f">= {t}: {'met' if round(ratio, 2) >= t else 'missed'}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


@table
def bench_peers_cpu() -> str:
    return peers_table(["cpu_bench_peers.json", "cpu_bench_peers_ppo.json"], sb3=True)


@table
def bench_peers_matched() -> str:
    return peers_table(["cpu_bench_matched.json"], target=True)


@table
def bench_peers_flat() -> str:
    return peers_table(["cpu_bench_flat.json"], target=True)


@table
def bench_walker4096() -> str:
    meta, rows = _bench_rows(RES / "bench_walker4096" / "bench_walker4096.json")
    brax = json.loads((RES / "bench_walker4096" / "brax_walker4096.json").read_text())["brax_sps"]
    ceiling = recorded([_ksps(r["ceiling_sps"]) for r in rows])
    lines = [
        f"| walker2d, 4096 envs, rollout {meta['rollout_length']} ({_bench_meta(meta)}) | steps/s "
        "| / ceiling "
        "| / brax PPO |",
        "|---|---:|---:|---:|",
        f"| our wrapped MJX env, random-action stepping (ceiling) | {ceiling} | 1 | |",
    ]
    for r in rows:
        lines.append(
            f"| ours, {_agent(r)} | {_ksps(r['train_sps'])} | {r['train_sps'] / r['ceiling_sps']:.2f} | "
            f"{r['train_sps'] / brax:.2f} |"
        )
    c = rows[0]["ceiling_sps"]
    lines.append(f"| brax PPO (steady epoch) | {_ksps(brax)} | {brax / c:.2f} | 1 |")
    return "\n".join(lines)


@table
def bench_host_quadx() -> str:
    rows = json.loads((RES / "bench_host_quadx_cpu" / "cpu_host_bench_quadx.json").read_text())
    lines = [
        "| vector | envs | raw | acting | training | update s |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['vector']} | {r['num_envs']} | {r['raw_steps_per_s']:.0f} | "
            f"{r['acting_steps_per_s']:.0f} | "
            f"{r['training_steps_per_s']:.0f} | {r['update_seconds']:.2f} |"
        )
    return "\n".join(lines)


@table
def bench_host_one_rollout_quiet() -> str:
    from statistics import median

    rows = jsonl(RES / "bench_host_one_rollout" / "rows_quiet.jsonl")
    lines = [
        "| env | side (code) | training env steps/s, reps in order | median | mean | load average (1 min) |",
        "|---|---|---|---:|---:|---|",
    ]
    med = {}
    for side in dict.fromkeys(r["side"] for r in rows):
        rs = sorted((r for r in rows if r["side"] == side), key=lambda r: r["rep"])
        v = [r["training_steps_per_s"] for r in rs]
        med[side] = (median(v), float(np.mean(v)))
        loads = [float(r["loadavg_1_5_15"].split()[0]) for r in rs]
        lines.append(
            f"| {rs[0]['env']}, {rs[0]['num_envs']} {rs[0]['vector']} envs | {side} ({rs[0]['code']}) | "
            f"{', '.join(f'{x:.0f}' for x in v)} | {med[side][0]:.0f} | {med[side][1]:.0f} | "
            f"{min(loads):.1f} to {max(loads):.1f} |"
        )
    if {"before", "after"} <= set(med):
        a, b = med["after"], med["before"]
        lines.append(f"| after / before | | | {a[0] / b[0]:.3f} | {a[1] / b[1]:.3f} | |")
    return "\n".join(lines)


# ------------------------------------------------------------ benchmarks.md: MJX against the C engine

AGREE = ENGINES / "agree_cpu.json"
TRANSFER = ENGINES / "transfer_cpu" / "transfer.json"


def _e(v: float | None) -> str:
    """An error in one significant figure and a half: 7.3e-8; exactly 0 as 0; missing as –."""
    if v is None:
        return "–"
    return "0" if v == 0 else re.sub(r"e([+-])0*(\d)", r"e\1\2", f"{v:.1e}").replace("e+", "e")


def _vs(a: float, b: float, lo: int = 2, hi: int = 3) -> str:
    """'a vs b' at the fewest decimals in [lo, hi] that tell them apart (hi if none does)."""
    d = next((d for d in range(lo, hi + 1) if num(a, d) != num(b, d)), hi)
    return f"{num(a, d)} vs {num(b, d)}"


@table
def engines_agree() -> str:
    d = json.loads(AGREE.read_text())
    m = re.search(r"(\d+) steps", d["run"]["command"])
    limit = int(m.group(1)) if m else None
    lines = [
        "| task | steps compared (to the first termination) | error after 1 / 5 / 20 steps | one step from "
        "the "
        "same state: max / median | reward, max abs. error | terminations | random-policy return, native vs "
        "mjx | episode length |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task, r in d.items():
        if task == "run":
            continue
        ps, rp = r["per_step"], r["random_policy"]
        n, nat, mjx = ps["steps_compared"], rp["native"], rp["mjx"]
        drift = ps["drift_rel_obs_err"]
        err = " / ".join(_e(drift.get(k)) for k in ("1", "5", "20"))
        err += "".join(f" ({float(v):.2g} at {k})" for k, v in drift.items() if int(k) > 20)
        steps = f"{n} (no termination)" if n == limit else str(n)
        term = (
            ("agree (none)" if n == limit else "agree")
            if ps["terminations_agree"]
            else ("**differ** (one engine ends an episode the other does not)")
        )
        ret = _vs(nat["return_mean"], mjx["return_mean"])
        if rp["return_diff_in_se"] >= 0.001:
            ret += f" ({rp['return_diff_in_se']:.2g} SE apart)"
        ln = _vs(nat["length_mean"], mjx["length_mean"], 2, 2)
        if rp["length_diff_in_se"] > 0:
            ln += f" ({rp['length_diff_in_se']:.2g} SE apart)"
        elif nat["length_mean"] == r.get("episode_length_limit"):
            ln += " (the limit)"
        lines.append(
            f"| {task} | {steps} | {err} | {_e(ps['one_step_rel_obs_err_max'])} / "
            f"{_e(ps['one_step_rel_obs_err_median'])} | {_e(ps['one_step_reward_abs_err_max'])} | {term} | "
            f"{ret} | "
            f"{ln} |"
        )
    return "\n".join(lines)


def _transfer_table(task: str, detail: bool) -> str:
    """transfer.json's rows of `task`: per training engine, each evaluation's mean return ± SE."""
    d = json.loads(TRANSFER.read_text())
    lines = ["| trained on | steps | C engine | MJX | gymnasium (host) |", "|---|---|---|---|---|"]
    for eng, name in (("native", "C engine"), ("mjx", "MJX")):
        r = d.get(f"{task} trained on {eng}")
        if r is None:
            continue
        fin = " / ".join(num(v, 1) for v in r["train_final_return"].values())
        cells = []
        for ev in ("native", "mjx", "gymnasium"):
            e = r["eval"][ev]
            if detail:
                cells.append(f"{e['return_mean']:.2f} ± {e['return_se']:.2f} ({e['length_mean']:.1f})")
            else:
                cells.append(
                    f"{e['return_mean']:.1f} ± {e['return_se']:.1f} ({e['episodes_at_limit']} of "
                    f"{e['episodes']} episodes reach the {e['episode_limit']}-step limit)"
                )
        lines.append(f"| {name} (final training return {fin}) | {r['train_steps']:,} | {' | '.join(cells)} |")
    return "\n".join(lines)


@table
def engines_transfer_pendulum() -> str:
    return _transfer_table("InvertedPendulum-v5", False)


@table
def engines_transfer_walker() -> str:
    return _transfer_table("Walker2d-v5", True)


# ---------------------------------------------------------- benchmarks.md: sweep-shaped programs

SWEEP_BENCH = RES / "bench_sweep"


def _sweep_row(r: dict[str, Any]) -> str:
    return (
        f"| `{r['env']}` (brax port) | {r['agents']} | {_k(r['train_sps'])} | {r['train_over_raw']:.2f} | "
        f"{r['wrapped_over_raw']:.2f} | {r['compile_s']:.1f} | {r['s_per_agent']:.1f} / "
        f"{r['s_per_agent_with_compile']:.1f} |"
    )


@table
def bench_sweep_rows() -> str:
    """bench_sweep/{cpu,gpu_h200}.jsonl: every row the script finished, with its recorded machine."""
    lines = [
        "| env | agents | train env steps/s | / brax raw stepping | our wrapped env / brax raw | compile s "
        "| s per 500k agent (without / with compile) |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    out = []
    for f in ("cpu.jsonl", "gpu_h200.jsonl"):
        rows = jsonl(SWEEP_BENCH / f)
        if not rows:
            continue
        meta = rows[0]["meta"]
        cmd = str(meta.get("command", NOT_RECORDED)).replace(
            "python experiments/bench_sweep.py", "python -m experiments.bench sweep"
        )
        out.append(f"`{f}` ({_bench_meta(meta)}; `{cmd}`):")
        out += ["", lines[0], lines[1], *(_sweep_row(r) for r in rows), ""]
    return "\n".join(out[:-1])


GPU_PARTS = RES / "figure1_gpu_h200"


@table
def gpu_sweep_parts() -> str:
    """The GPU script's sweep-shaped parts, each from the rows its part wrote."""
    fig = {r["task"]: r for r in jsonl(GPU_PARTS / "timing.jsonl")}
    ov = {r["task"]: r for r in jsonl(GPU_PARTS / "overlap" / "figure1_overlap.jsonl")}
    cache = {r["run"]: r for r in jsonl(RES / "compile_cache_h200" / "cache.jsonl")}
    a256 = jsonl(RES / "agents256_h200" / "agents256.jsonl")[0]
    meta, rows = _bench_rows(RES / "bench_walker_h200" / "bench_walker.json")
    by = {(r["num_envs"], r["algo"]): r for r in rows}
    envs = sorted({r["num_envs"] for r in rows})
    k = len(str(fig["walker2d"]["option_counts"]).split("/"))
    n = int(fig["walker2d"]["seeds_per_count"])
    both = ov["both"]["wall_s"]
    hw = recorded(
        [describe(r) for r in [*fig.values(), *ov.values(), *cache.values(), a256]]
        + [f"{meta.get('device_kind', NOT_RECORDED)}, jax {meta.get('jax', NOT_RECORDED)}"]
    )
    lines = [
        f"| what ({hw}) | result | part |",
        "|---|---|---|",
        f"| Figure 1's MJX part, packed: 2 tasks x {k} option counts x {n} seeds x 500k, paper settings | "
        f"{sum(r['wall_s'] for r in fig.values()):.0f} s wall, compile included (pendulum "
        f"{fig['inverted_pendulum']['wall_s']:.1f} s, walker {fig['walker2d']['wall_s']:.1f} s); one task "
        "after "
        "the other | `figure1` |",
        "| the same two programs started at once (each given 45 % of the GPU's memory) | "
        f"**{both:.0f} s wall**, compile included (pendulum {ov['inverted_pendulum']['wall_s']:.1f} s, "
        "walker "
        f"{ov['walker2d']['wall_s']:.1f} s: compiles {ov['inverted_pendulum']['compile_s']:.0f} / "
        f"{ov['walker2d']['compile_s']:.0f} s run side by side on the host CPU); target <= 300 s: "
        f"{'met' if both <= 300 else 'missed'} | `figure1_overlap` |",
        "| persistent compilation cache, Walker2d `oc-jax train` (num_envs 250, 10k steps) | "
        f"compile {cache['cold']['compile_s']:.1f} s cold, {cache['warm']['compile_s']:.1f} s warm (wall "
        f"{cache['cold']['wall_s']:.1f} / {cache['warm']['wall_s']:.1f} s) | `cache` |",
        f"| {a256['agents']} Walker2d agents (2 options) x 500k steps, one program | {a256['wall_s']:.0f} "
        "s wall "
        f"(compile {a256['compile_seconds']:.0f} s), {a256['s_per_agent']:.2f} s per agent, "
        f"{a256['steps_per_second'] / 1000:.0f}k env steps/s training; target <= 1.4 s per agent: "
        f"{'met' if a256['s_per_agent'] <= 1.4 else 'missed'} | `agents256` |",
        f"| Walker2d, rollout {meta['rollout_length']}, ours / brax PPO (same run), 2 options / PPO | "
        + "; ".join(
            f"{by[(e, 'oc')]['ours_over_brax']:.2f} / {by[(e, 'ppo')]['ours_over_brax']:.2f} at {e} envs"
            for e in envs
        )
        + " | `ratios` |",
        f"| Walker2d, rollout {meta['rollout_length']}, ours / our wrapped env's random-action stepping "
        "(same run; "
        "`experiments.bench step`'s ceiling), 2 options / PPO | "
        + "; ".join(f"{by[(e, 'oc')]['ratio']:.2f} / {by[(e, 'ppo')]['ratio']:.2f} at {e} envs" for e in envs)
        + " | `ratios` |",
    ]
    return "\n".join(lines)


# ------------------------------------------------- benchmarks.md: sharding, checkpoints, auto-reset


@table
def bench_sharding_gpu() -> str:
    d = json.loads((RES / "sharding" / "sharding_gpu_h100_2026-12-14.json").read_text())
    m, r = d["meta"], d["rows"][0]
    ratios = [u / s for u, s in zip(r["chunk_s_unsharded"], r["chunk_s_sharded"])]
    return (
        f"**The sharded path on one GPU** ({_bench_meta(m)}; `python -m experiments.bench sharding --modes "
        f"overhead --env {m['env']} --num-envs {r['num_envs']} --seeds {r['seeds']} --reps {m['reps']}`, "
        f"the `{m['env']}` brax port; "
        f"`experiments/results/sharding/sharding_gpu_h100_2026-12-14.{{json,md}}`): "
        f"{r['seeds']} vmapped seeds × {r['num_envs']} envs, {m['num_options']} options, rollout "
        f"{m['rollout_length']}, {m['update_epochs']} epochs × {m['num_minibatches']} minibatches. Unsharded "
        f"`jax.jit(jax.vmap(train_chunk))` {r['unsharded_sps'] / 1000:.0f}k env steps/s, `shard_trainer` "
        "on a "
        f"1 × 1 mesh {r['sharded_sps'] / 1000:.0f}k: **{r['sharded_over_unsharded']:.3f}**, the ratio of the "
        f"medians of {m['reps']} alternating timed chunks; chunk by chunk the ratio ranges "
        f"{min(ratios):.2f}–{max(ratios):.2f} (mean {np.mean(ratios):.3f}), so the difference is within the "
        f"run's own spread. Both optimised programs have "
        f"{'the same' if r['same_ops'] else 'different'} HLO opcode counts; compile "
        f"{r['compile_s'][0]:.1f} vs "
        f"{r['compile_s'][1]:.1f} s."
    )


def _ckpt(path: Path, cmd: str) -> str:
    c = json.loads(path.read_text())
    saves = c["save_s_all"]
    return (
        f"`{cmd}` ({c['device']}; {c['platform']}): state {c['state_mb']:.2f} MB ({c['num_seeds']} vmapped "
        "seeds), "
        f"one save {c['save_s']:.2f} s (median of {len(saves)}; {min(saves):.2f}–{max(saves):.2f} s, the "
        "first "
        f"{saves[0]:.2f} s), restore {c['restore_s']:.2f} s, one chunk ({c['updates_per_chunk']} updates × "
        f"{c['horizon']} steps × {c['num_seeds']} seeds) {c['chunk_s']:.1f} s: a save is "
        f"{100 * c['save_over_chunk']:.1f} % of a chunk, **{100 * c['overhead_share']:.2f} %** of wall "
        "time at "
        f"`checkpoint_every: {c['checkpoint_every']}`"
    )


@table
def bench_checkpoint() -> str:
    d = RES / "bench_checkpoint"
    return (
        "On the CPU, "
        + _ckpt(
            d / "cpu_bench_checkpoint_pendulum.json",
            "python -m experiments.bench checkpoint --config configs/inverted_pendulum.yaml --seeds 2 "
            "--chunks 3",
        )
        + ". On one GPU, "
        + _ckpt(
            d / "gpu_bench_checkpoint_pendulum_h100.json",
            "python -m experiments.bench checkpoint --config configs/inverted_pendulum.yaml --seeds 16",
        )
        + "."
    )


@table
def bench_autoreset() -> str:
    r = json.loads((RES / "bench_autoreset_cpu" / "cpu_bench_autoreset_walker.json").read_text())[0]
    return (
        f"`python -m experiments.bench autoreset --env {r['env']} --num-envs {r['num_envs']} --rollout "
        f"{r['rollout']}` ({r['device']}, jax {r.get('jax', NOT_RECORDED)}; the `{r['env']}` brax port, raw "
        f"vmapped stepping in rollouts of {r['rollout']} steps): per-step fresh reset (the default) "
        f"{r['with_autoreset_sps']:.0f} steps/s, `reset_pool: true` {r['reset_pool_sps']:.0f}, no "
        "AutoReset at all "
        f"{r['without_sps']:.0f}. The per-step reset costs {100 * (1 - r['ratio']):.0f} % of raw stepping "
        "and "
        f"`reset_pool` removes it ({r['reset_pool_sps'] / r['with_autoreset_sps']:.2f} × the default; "
        f"{r['pool_ratio']:.2f} × no reset). Compile {r['compile_with_s']:.0f} s with the per-step reset, "
        f"{r['compile_pool_s']:.0f} s with the pool, {r['compile_without_s']:.0f} s without any reset."
    )


# ------------------------------------------------------------- benchmarks.md: the profile's rows

PROFILE = RES / "profile"


@table
def profile_update() -> str:
    cpu = jsonl(PROFILE / "cpu_ab.jsonl")
    gpu = jsonl(PROFILE / "gpu_h200_ab.jsonl")
    names = {
        "default": "default config",
        "configs/walker2d.yaml": "paper walker2d",
        "configs/ppo_walker2d.yaml": "PPO walker2d",
        "configs/inverted_pendulum.yaml": "paper pendulum",
        "configs/oc_mujoco.yaml": "`oc_mujoco`",
    }
    rs = [r["ratio"] for r in cpu]
    per = ", ".join(
        f"{names.get(r['config'], r['config'])} {r['per_minibatch_step_ms_baseline']:.3f} -> "
        f"{r['per_minibatch_step_ms']:.3f} ms"
        for r in cpu
    )
    cb = [r["update_compile_s"]["baseline"] for r in cpu]
    cc = [r["update_compile_s"]["current"] for r in cpu]
    g = ", ".join(f"{r['ratio']:.2f} x ({names.get(r['config'], r['config'])})" for r in gpu)
    loads = [r["load_average"] for r in cpu]
    return (
        f"On the CPU (`profile/cpu_ab.jsonl`: {recorded([describe(r) for r in cpu])}, 1-minute load "
        f"{min(loads):.1f} to {max(loads):.1f}), keeping each network's parameters and Adam moments flat "
        "through "
        f"the minibatch scan made a minibatch step {min(rs):.2f}-{max(rs):.2f} x as long as before ({per}) "
        "and "
        f"took the update's compile from {min(cb):.1f}-{max(cb):.1f} s to {min(cc):.1f}-{max(cc):.1f} s. "
        "On one "
        f"GPU (`profile/gpu_h200_ab.jsonl`: {recorded([describe(r) for r in gpu])}), with the summed "
        "metrics as "
        f"well, a step took {g} as long."
    )


@table
def profile_compile() -> str:
    r = next(r for r in jsonl(PROFILE / "cpu_idle.jsonl") if r["config"] == "default")
    c = r["compile_s"]
    parts = c["rollout"] + c["update"] + c["prepare"]
    return (
        "Where the default run's compile goes (`profile/cpu_idle.jsonl`, `--config default`: the config "
        "of the "
        f"time, the `{r['env']}` brax port on MJX; {describe(r)}, 1-minute load {r['load_average']:.1f}; "
        "each "
        f"part compiled alone): the rollout (env step, wrappers, the policy step) {c['rollout']:.1f} s, "
        "the update "
        f"{c['update']:.1f} s, the targets {c['prepare']:.1f} s, and the whole iteration "
        f"{c['iteration']:.1f} s, so "
        f"the metrics and the glue between the parts add about {c['iteration'] - parts:.1f} s. The rollout "
        "is "
        f"{100 * c['rollout'] / c['iteration']:.0f} % of it."
    )


def _rollout_share(cfg: str) -> float:
    r = next(r for r in jsonl(PROFILE / "cpu_idle.jsonl") if r["config"] == cfg)
    return r["rollout_s"] / (r["rollout_s"] + r["prepare_s"] + r["minibatch_loop_s"])


# ------------------------------------------------------------ benchmarks.md: Figure 1 --small timing


def _programs(d: dict[str, Any], task: str) -> tuple[float, float] | None:
    p = d.get(f"{task}_programs")
    return (float(p[0]["compile_seconds"]), float(p[0]["train_seconds"])) if p else None


def _task_walls(d: dict[str, Any], names: dict[str, str]) -> str:
    out = []
    for task, name in names.items():
        if task in d:
            pr = _programs(d, task)
            extra = f" (compile {pr[0]:.0f} s, train {pr[1]:.0f} s)" if pr else ""
            out.append(f"{name} {d[task][0]['wall_seconds']:.1f} s{extra}")
    return ", ".join(out)


V5_NAMES = {
    "inverted_pendulum": "InvertedPendulum-v5",
    "walker2d": "Walker2d-v5",
    "quadx_waypoints": "QuadX twin",
}
PORT_NAMES = {
    "inverted_pendulum": "InvertedPendulum",
    "walker2d": "Walker2d",
    "quadx_waypoints": "QuadX twin",
}


@table
def figure1_small_timing() -> str:
    t = json.loads((SMALL / "figure1_timing_earlier_code.json").read_text())
    s = json.loads((SMALL / "figure1_timing_side_by_side.json").read_text())
    o = json.loads((SMALL / "figure1_timing_one_operand_callbacks.json").read_text())
    now = json.loads((SMALL / "figure1_timing.json").read_text())
    wall = t["elapsed_wall_seconds_of_the_command"]
    cpu = [r for r in jsonl(SMALL / "cpu_time.jsonl") if r["panel"] == "figure1_small"][-1]
    return "\n\n".join(
        [
            f"**The committed figure, today's code** (`{cpu['command']}` under `/usr/bin/time -v`, "
            f"beside other jobs; {provenance.describe(cpu.get('runtime'))}; `figure1_timing.json`, "
            f"`cpu_time.jsonl`): {_task_walls(now, V5_NAMES)} side by side, **{cpu['wall_s']:.0f} s** "
            f"for the command, {(cpu['user_s'] + cpu['sys_s']) / 60:.1f} CPU-min (target <= 8 min: "
            f"**{'met' if cpu['wall_s'] <= 480 else 'missed'}**).",
            f"**Under load, earlier code** (`{t['command']}`; {t['hardware']}; {t['date']}; "
            "`figure1_timing_earlier_code.json`): "
            f"{_task_walls(t, V5_NAMES)}, **{wall:.0f} s** for the command (target <= 8 min: "
            f"**{'met' if wall <= 480 else 'missed'}** under this load).",
            "**Tasks side by side** (the default of `--small` on a CPU: each task its own `oc-jax sweep "
            "--resume` "
            "process, one per core; `figure1_timing_side_by_side.json`, which records no machine, date or "
            "load): "
            f"{_task_walls(s, V5_NAMES)} (each from its process start), "
            f"**{s['figure'][0]['wall_seconds']:.1f} s** "
            f"inside the command's own timer (target <= 8 min: "
            f"{'met' if s['figure'][0]['wall_seconds'] <= 480 else 'missed'}).",
            "**The same, after the C engine's callbacks moved to one operand, the per-step reset to ended "
            "envs only "
            "and the thread pool to Walker2d-v5's 8 envs** (`figure1_timing_one_operand_callbacks.json`, "
            "which "
            f"records no machine, date or load either): {_task_walls(o, V5_NAMES)}, "
            f"**{o['figure'][0]['wall_seconds']:.1f} s** inside the command's own timer.",
        ]
    )


@table
def figure1_small_brax_timing() -> str:
    b = SMALL.with_name("figures_small_brax_ports")
    t = json.loads((b / "figure1_timing.json").read_text())
    f = json.loads((b / "figure1_mjx_timing_flat_update.json").read_text())
    mjx = ("inverted_pendulum", "walker2d")
    before = sum(t[k][0]["wall_seconds"] for k in mjx)
    after = sum(f[k][0]["wall_seconds"] for k in mjx)
    return "\n\n".join(
        [
            f"**On brax's ports, earlier (MJX)** (`python -m experiments.paper.figures figure1 --small`; "
            f"{t['hardware']}; each task one packed program; "
            "`figures_small_brax_ports/figure1_timing.json`): "
            f"{_task_walls(t, PORT_NAMES)}: **{t['total_wall_seconds']:.0f} s** for the whole small "
            "figure. The two "
            f"MJX panels take {before:.0f} s, against a target of 12 min "
            f"({'met' if before <= 720 else f'missed by {(before - 720) / 60:.1f} min'}).",
            f"The two MJX panels again with the flat update ({f['code']}; `"
            + f["command"].replace("python experiments/figures.py", "python -m experiments.paper.figures")
            + f"`; {f['hardware']}; "
            f"`figure1_mjx_timing_flat_update.json`): {_task_walls(f, PORT_NAMES)}, **{after:.0f} s** for "
            "both, "
            f"against {before:.0f} s before (target 12 min: "
            f"{'met' if after <= 720 else f'missed by {(after - 720) / 60:.1f} min'}). The walker "
            "iteration spends "
            f"{100 * _rollout_share('configs/walker2d.yaml'):.0f} % of its time in the rollout "
            "(`profile/cpu_idle.jsonl`: rollout over rollout, targets and minibatch loop).",
        ]
    )


# ------------------------------------------------- benchmarks.md: GPU throughput, peers' findings


def _span(v: list[float], d: int = 2) -> str:
    lo, hi = min(v), max(v)
    return f"{lo:.{d}f}" if f"{lo:.{d}f}" == f"{hi:.{d}f}" else f"{lo:.{d}f}–{hi:.{d}f}"


@table
def gpu_pendulum_2opt() -> str:
    d = RES / "pendulum_2opt_gpu"
    s = json.loads((d / "gpu_pendulum_2opt_4seeds_summary.json").read_text())
    fin = list(s["final_return"].values())
    return (
        f"On one GPU ({describe(s)}; the file's name and folder say H100), `oc-jax train --seeds "
        f"{len(s['seeds'])} "
        "--set num_envs=256 horizon=16384 num_minibatches=32 total_steps=327680` on the "
        f"`{s['env']}` brax port trained {len(s['seeds'])} vmapped seeds at "
        f"**{s['steps_per_second'] / 1000:.0f}k env steps/s** (compile {s['compile_seconds']:.0f} s); its "
        "curve and "
        "summary are in `experiments/results/pendulum_2opt_gpu/` (20 updates only, so returns "
        f"{min(fin):.0f}–{max(fin):.0f}: with a 16k-step horizon that is too few updates to balance the "
        "pole — a "
        "batch-size point, not a speed one)."
    )


@table
def bench_h200_peers() -> str:
    meta, rows = _bench_rows(RES / "bench_h200" / "bench_h200_2026-12-13.json")
    pend = [r["ours_over_brax"] for r in rows if r["env"] == "inverted_pendulum" and r.get("ours_over_brax")]
    walk = [r for r in rows if r["env"] == "walker2d" and r.get("ours_over_brax")]
    ceil = [r["ratio"] for r in rows if r.get("ratio")]
    envs = sorted(
        {r["num_envs"] for r in rows if r["env"] == "inverted_pendulum" and r.get("ours_over_brax")}
    )
    opts = sorted(
        {r["num_options"] for r in rows if r["env"] == "inverted_pendulum" and r.get("ours_over_brax")}
    )
    return (
        f"**Against brax's PPO, one GPU** ({_bench_meta(meta)}; `experiments/bench/step.py --rollout-length "
        f"{meta['rollout_length']} --brax-ppo`; full table, command and caveats in "
        "`experiments/results/bench_h200/bench_h200_2026-12-13.md`): our OC-PPO trained at "
        f"{_span(pend, 1)}× brax PPO's steady `training/sps` on the MJX `inverted_pendulum` brax port "
        f"({' and '.join(map(str, envs))} envs, {'/'.join(map(str, opts))} options) and at "
        + ", ".join(f"{r['ours_over_brax']:.2f}× on `walker2d` with {r['num_envs']} envs" for r in walk)
        + f"; ours/ceiling was {_span(ceil)} at these small rollouts. brax PPO needs a small compatibility "
        "shim on current jax (in `experiments/bench/step.py`)."
    )


@table
def bench_walker4096_findings() -> str:
    meta, rows = _bench_rows(RES / "bench_walker4096" / "bench_walker4096.json")
    brax = json.loads((RES / "bench_walker4096" / "brax_walker4096.json").read_text())["brax_sps"]
    ours = [r["train_sps"] / r["ceiling_sps"] for r in rows]
    return (
        f"At this size both trainers are bound by MJX stepping; we are at {_span(ours)} of the ceiling and "
        f"brax's PPO at {brax / rows[0]['ceiling_sps']:.2f}, so ours is on par with it rather than ahead "
        "(the lead over brax PPO above holds at small batches, where its per-epoch overhead dominates). "
        "brax's "
        "sps is from one steady epoch (its first two epochs compile)."
    )


def _peer_rows(files: list[str]) -> list[dict[str, Any]]:
    return [r for f in files for r in _bench_rows(PEERS / f)[1]]


@table
def bench_peers_cpu_findings() -> str:
    rows = _peer_rows(["cpu_bench_peers.json", "cpu_bench_peers_ppo.json"])
    by = {(r["num_envs"], r["algo"], r["num_options"]): r for r in rows}
    sb3 = {r["num_envs"]: r["train_sps"] / r["sb3_sps"] for r in rows if "sb3_sps" in r}
    ppo, oc2, oc1 = by[(128, "ppo", 1)], by[(128, "oc", 2)], by[(128, "oc", 1)]
    raw = [r["ceiling_sps"] / r["train_sps"] for r in rows]
    return (
        f"Against the CPU peers: {sb3[128]:.1f} × SB3 at 128 envs, {sb3[8]:.1f} × with the 8-env default; "
        "our "
        f"PPO runs at {ppo['train_sps'] / ppo['brax_sps']:.2f} × brax PPO, **the option agent at "
        f"{oc2['train_sps'] / oc2['brax_sps']:.2f} with 2 options and "
        f"{oc1['train_sps'] / oc1['brax_sps']:.2f} "
        f"with 1**. What limits it: on the CPU the update dominates (raw stepping is {_span(raw, 1)} × our "
        "training rate), and the option agent's update does more work per sample than PPO's: every option's "
        "policy head runs on every sample (the masked all-options loss, `losses.py`), plus the termination "
        "head "
        f"and Q_Ω over all options, so with 2 options our training runs at 1 / "
        f"{ppo['train_sps'] / oc2['train_sps']:.1f} of our PPO's here."
    )


@table
def bench_peers_flat_findings() -> str:
    old = {(r["num_envs"], r["algo"], r["num_options"]): r for r in _peer_rows(["cpu_bench_matched.json"])}
    new = {(r["num_envs"], r["algo"], r["num_options"]): r for r in _peer_rows(["cpu_bench_flat.json"])}
    rise = {
        (k, col): new[k][col] / old[k][col] - 1
        for k in new
        if k in old
        for col in ("brax_sps", "ceiling_sps")
    }
    both = [v for v in rise.values()]
    oc2 = [
        f"{_ksps(old[k]['train_sps'])} -> {_ksps(new[k]['train_sps'])}"
        for k in sorted(new)
        if k[1:] == ("oc", 2)
    ]
    b8 = [v for (k, c), v in rise.items() if k[0] == 8 and c == "brax_sps"]
    c8 = [v for (k, c), v in rise.items() if k[0] == 8 and c == "ceiling_sps"]
    return (
        "Every column is faster than in the run above, brax's PPO and the raw-stepping ceiling included, "
        "though "
        f"neither of those changed: these two rose by {100 * min(both):.0f}-{100 * max(both):.0f} % "
        "between the runs. "
        f"So the absolute gains (2 options: {' and '.join(oc2)}) cannot be credited to the update alone, "
        "and only "
        f"the ratios inside one run compare. At 8 envs brax's PPO measured {100 * max(b8):.0f} % faster "
        "than before "
        f"while the ceiling rose {100 * max(c8):.0f} %, so the 8-env ratios fell. The update's own gain, "
        "measured "
        "in one process, is in the profile paragraph below."
    )


@table
def bench_host_one_rollout_loaded() -> str:
    from statistics import median

    rows = jsonl(RES / "bench_host_one_rollout" / "rows.jsonl")
    lines = [
        "| env | clock | before | after | after / before |",
        "|---|---|---|---|---|",
    ]
    groups = dict.fromkeys((r["env"], r["num_envs"], r["vector"], r["clock"].split()[0]) for r in rows)
    for env, n, vec, clock in groups:
        g = [
            r
            for r in rows
            if (r["env"], r["num_envs"], r["vector"], r["clock"].split()[0]) == (env, n, vec, clock)
        ]
        side = {sd: [r for r in g if r["side"] == sd] for sd in ("before", "after")}
        reps = min(len(v) for v in side.values())
        if reps == 1:
            cells = [
                f"{v[0]['training_steps_per_s']:.1f} "
                f"({100 * v[0]['training_steps_per_s'] / v[0]['raw_steps_per_s']:.0f} "
                "% of raw)"
                for v in side.values()
            ]
            ratio = side["after"][0]["training_steps_per_s"] / side["before"][0]["training_steps_per_s"]
            how = "1 rep"
        else:
            agg, word = (median, "median") if clock == "wall" else (lambda x: float(np.mean(x)), "mean")
            vals = {sd: agg([r["training_steps_per_s"] for r in v]) for sd, v in side.items()}
            cells = [f"{word} {vals[sd]:.0f}" for sd in ("before", "after")]
            ratio = vals["after"] / vals["before"]
            how = f"{reps} reps" + (" (ABBA)" if clock == "wall" else "")
        label = "wall" if clock == "wall" else "CPU seconds"
        lines.append(
            f"| {env}, {n} {vec} env{'s' if n != 1 else ''} | {label}, {how} | {cells[0]} | {cells[1]} | "
            f"{ratio:.2f} |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------- XLA's CPU instruction-set cap

ISA = RES / "isa"  # every *.jsonl: one file per machine and call of `python -m experiments.bench isa`


def jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()] if path.is_file() else []


def _cpu_of(r: dict[str, Any]) -> str:
    """The machine a row ran on, without the cap it ran under (that is the row's setting)."""
    rt = r.get("runtime")
    if not isinstance(rt, dict):
        return NOT_RECORDED
    cpu = {k: v for k, v in (rt.get("cpu") or {}).items() if k != "xla_max_isa"}
    return re.sub(r", XLA ISA [^)]*", "", provenance.describe({**rt, "cpu": cpu}))


def _libs_of(r: dict[str, Any]) -> tuple[str, ...]:
    """The library versions that decide a run's arithmetic besides the CPU: rows compare across
    machines only where these agree."""
    v = (r.get("runtime") or {}).get("versions") or {}
    return tuple(str(v.get(k)) for k in ("jax", "jaxlib", "mujoco", "numpy", "flax", "optax"))


def isa_table(path: Path = ISA) -> str:
    """`python -m experiments.bench isa`'s rows (every OUT/*.jsonl under `path`, in name order): per
    machine and run, the median train seconds under the AVX2 cap and without it (native), their
    ratio, whether the metrics hashes agree between the settings, and, for each setting, whether
    the machines with the same library versions (jax, jaxlib, mujoco, numpy, flax, optax) agree."""
    from statistics import median

    rows = [r for f in sorted(Path(path).glob("*.jsonl")) for r in jsonl(f)]
    # (run, isa, libs) -> {machine -> hashes}
    seen: dict[tuple[Any, ...], dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for r in rows:
        seen[(r["run"], r["isa"], _libs_of(r))][_cpu_of(r)].add(r["metrics_sha256"])

    def across(r: dict[str, Any]) -> str:
        by_machine = seen[(r["run"], r["isa"], _libs_of(r))]
        if len(by_machine) == 1:
            return "one machine"
        n = len(set().union(*by_machine.values()))
        return (f"bit-identical on {len(by_machine)}" if n == 1
                else f"differ ({n} hashes on {len(by_machine)})")

    machines = list(dict.fromkeys(_cpu_of(r) for r in rows))
    lines = [
        "| machine (recorded) | run | repeats | train s, AVX2 cap (median) | train s, native (median) "
        "| native / AVX2 | metrics, AVX2 vs native | AVX2 metrics across machines | native metrics "
        "across machines |",
        "|---|---|---:|---:|---:|---:|---|---|---|",
    ]
    for m in machines:
        for run in dict.fromkeys(r["run"] for r in rows if _cpu_of(r) == m):
            by = {
                i: [r for r in rows if _cpu_of(r) == m and r["run"] == run and r["isa"] == i]
                for i in ("AVX2", "native")
            }
            if not any(by.values()):
                continue
            med = {i: median(float(r["train_seconds"]) for r in by[i]) if by[i] else None for i in by}
            hashes = {i: {r["metrics_sha256"] for r in by[i]} for i in by}
            if not all(by.values()):
                agree = "one setting run"
            elif any(len(h) > 1 for h in hashes.values()):
                agree = "repeats of one setting differ"
            else:
                agree = "bit-identical" if hashes["AVX2"] == hashes["native"] else "differ"
            sec = {i: "—" if med[i] is None else f"{med[i]:.2f}" for i in med}
            ratio = "—" if None in med.values() else f"{med['native'] / med['AVX2']:.3f}"
            cmd = next(r for i in by for r in by[i])["cmd"]
            lines.append(
                f"| {m} | `{cmd}` | {min(len(v) for v in by.values() if v)} | {sec['AVX2']} | "
                f"{sec['native']} | {ratio} | {agree} | "
                f"{across(by['AVX2'][0]) if by['AVX2'] else '—'} | "
                f"{across(by['native'][0]) if by['native'] else '—'} |"
            )
    return "\n".join(lines)


TABLES["xla-cpu-instruction-set"] = isa_table

def isa_machines_table(path: Path = ISA) -> str:
    """Per run, cap and library set measured on more than one machine (the rows of every OUT/*.jsonl
    under `path`): each machine's metrics hash (first 8 hex digits) and whether they are equal."""
    rows = [r for f in sorted(Path(path).glob("*.jsonl")) for r in jsonl(f)]
    caps = ("SSE4_2", "AVX", "AVX2", "native")
    seen: dict[tuple[Any, ...], dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for r in rows:
        seen[(r["run"], r["isa"], _libs_of(r))][_cpu_of(r)].add(r["metrics_sha256"])
    lines = ["| run | XLA CPU cap | jax | metrics hash per machine (recorded) | across machines |",
             "|---|---|---|---|---|"]
    for (run, isa, libs), by in sorted(seen.items(), key=lambda kv: (kv[0][0], caps.index(kv[0][1])
                                                                     if kv[0][1] in caps else 9, kv[0][2])):
        if len(by) < 2:
            continue
        cmd = next(r["cmd"] for r in rows if r["run"] == run)
        per = "; ".join(f"{m}: `{'/'.join(sorted(h))[:8]}`" for m, h in by.items())
        n = len(set().union(*by.values()))
        lines.append(f"| `{cmd.replace('OC_JAX_CPU_ISA=' + isa + ' ', '')}` | {isa} | {libs[0]} | {per} | "
                     f"{'bit-identical' if n == 1 else 'differ'} |")
    return "\n".join(lines)


TABLES["xla-cpu-caps-across-machines"] = isa_machines_table  # benchmarks.md#xla-cpu-instruction-set
  # benchmarks.md#xla-cpu-instruction-set


# ------------------------------------------------ the full-size v5 figures: finals and CPU time
TABLES["figure1_v5"] = lambda: figure1_v5(FIGS_V5)
TABLES["figure2_v5"] = lambda: figure2_v5(FIGS_V5)
TABLES["readme_results"] = lambda: readme_results(FIGS_V5)


@table
def small_seeds() -> str:
    """How often k seeds of a --small run keep the full-size ordering (small_seeds/small_seeds.json)."""
    f = RES / "small_seeds" / "small_seeds.json"
    d = json.loads(f.read_text())
    ks = sorted({int(k) for t in d["tasks"].values() for k in t["p_same_order"]})
    lines = ["| task | small run's steps | ordering, all seeds | " + " | ".join(
        f"P(same), {k} seeds" for k in ks) + " |", "|---|---|---|" + "---|" * len(ks)]
    for task, t in d["tasks"].items():
        p = t["p_same_order"]
        lines.append(f"| {task} | {t['steps'] // 1000}k | {' > '.join(t['order'])} ({t['seeds']} seeds) | "
                     + " | ".join(f"{p[str(k)]:.2f}" if str(k) in p else "–" for k in ks) + " |")
    return "\n".join(lines) + f"\n\n({d['draws']} bootstrap draws per cell; data: `{d['source']}`.)"


@table
def figures_v5_cpu_time(path: Path | None = None) -> str:
    """Each full-size panel's CPU time, from its /usr/bin/time -v report (figures/cpu_time.jsonl,
    or the cpu_time.jsonl `path` of another job)."""
    lines = ["| panel | command | CPU time, user + system | wall | CPU share | peak memory "
             "| machine (recorded) |", "|---|---|---|---|---|---|---|"]
    for r in jsonl(path or FIGS_V5 / "cpu_time.jsonl"):
        cpu = r["user_s"] + r["sys_s"]
        lines.append(f"| {r['panel']} | `{r['command']}` | {cpu / 60:.1f} CPU-min | "
                     f"{r['wall_s'] / 60:.1f} min | {r['cpu_percent']:.0f} % | "
                     f"{r['max_rss_mb'] / 1024:.1f} GiB | {provenance.describe(r.get('runtime'))} |")
    return "\n".join(lines)


# -------------------------------------------------------------------- docs/quadx.md: the twin vs PyFlyt

QUADX_VAL = RES / "quadx_validation" / "quadx_validation.json"


def _vmax(rows: list[dict[str, Any]], key: str) -> float | None:
    v = [r[key] for r in rows if r.get(key) is not None]
    return max(v) if v else None


@table
def quadx_replay() -> str:
    rows = [r for r in json.loads(QUADX_VAL.read_text())["rows"] if r["check"] == "replay"]
    seqs = list(dict.fromkeys(r["sequence"] for r in rows))
    vel = ", ".join(
        f"{_e(_vmax([r for r in rows if r['sequence'] == q], 'lin_vel_err_max_before_end'))} ({q})"
        for q in seqs
    )
    flags = all(r["first_flag_mismatch"] == -1 for r in rows)
    reach = all(r["reached_pyflyt"] == r["reached_twin"] for r in rows)
    wp = [r["reached_twin"] for r in rows if r["sequence"] == "waypoints"]
    lines = [
        f"| quantity (max over the {len(rows)} episodes) | after 1 s (30 steps) | after 5 s (150 steps) "
        "| any step before the end |",
        "|---|---|---|---|",
        f"| position error (m) | {_e(_vmax(rows, 'pos_err_1s'))} | {_e(_vmax(rows, 'pos_err_5s'))} | "
        f"{_e(_vmax(rows, 'pos_err_max_before_end'))} |",
        f"| quaternion error | | | {_e(_vmax(rows, 'quat_err_max_before_end'))} |",
        f"| body velocity error (m/s) | | | {vel} |",
        f"| body rate error (rad/s) | | | {_e(_vmax(rows, 'ang_vel_err_max_before_end'))} |",
        f"| reward error | | | {_e(_vmax(rows, 'reward_err_max_before_end'))} (end step: "
        f"{_e(_vmax(rows, 'reward_err_terminal'))}) |",
        "| terminated / truncated flags | "
        f"{'identical at every step of all' if flags else 'differ in some of the'} "
        f"{len(rows)} episodes | | |",
        f"| waypoints reached | {'identical' if reach else 'differ'}"
        + (f" ({max(wp)} of 4 in `waypoints`)" if wp else "")
        + " | | |",
    ]
    return "\n".join(lines)


@table
def quadx_noise_distribution() -> str:
    r = next(r for r in json.loads(QUADX_VAL.read_text())["rows"] if r["check"] == "distribution")

    def c(x: dict[str, Any], d: int) -> str:
        return f"{num(x['mean'], d)} [{num(x['ci95'][0], d)}, {num(x['ci95'][1], d)}]"

    lines = [f"| {r['policy']} policy, {r['episodes']} episodes each | PyFlyt | twin |", "|---|---|---|"]
    for key, name, d in (
        ("length", "episode length", 1),
        ("return", "return", 1),
        ("reached", "waypoints reached", 3),
    ):
        lines.append(f"| {name} | {c(r['pyflyt'][key], d)} | {c(r['twin'][key], d)} |")
    return "\n".join(lines)


@table
def quadx_transfer_full() -> str:
    rows = json.loads((RES / "quadx_transfer" / "quadx_transfer.json").read_text())["rows"]
    lines = [
        "| agent (trained on) | evaluated in | episodes | return, mean [95 % CI] | waypoints / episode | "
        "all 4 reached "
        "| length |",
        "|---|---|---|---|---|---|---|",
    ]
    last = None
    for r in rows:
        s = json.loads((REPO / r["run"] / "summary.json").read_text())
        where = "host PyFlyt" if str(s.get("env", "")).startswith("pyflyt:") else "the twin"
        agent = (
            "same"
            if r["run"] == last
            else f"our PPO, {s['env_steps_per_seed']:,} steps on {where} ({r['run']}, seed {r['agent_seed']})"
        )
        last = r["run"]
        ev = "PyFlyt" if r["eval_env"].startswith("pyflyt:") else "twin"
        lines.append(
            f"| {agent} | {ev} | {r['episodes']} | {num(r['return']['mean'])} "
            f"[{num(r['return']['ci95'][0])}, "
            f"{num(r['return']['ci95'][1])}] | {r['waypoints']['mean']:.2f} "
            f"[{r['waypoints']['ci95'][0]:.2f}, "
            f"{r['waypoints']['ci95'][1]:.2f}] | {100 * r['all_4_reached']:.0f} % | "
            f"{r['length']['mean']:.0f} |"
        )
    return "\n".join(lines)


@table
def quadx_learning_windows() -> str:
    """Mean training episode return in a ±60k-step window of each one-seed run's metrics.jsonl."""
    lines = ["| env steps | 100k | 200k | 300k | 400k |", "|---|---|---|---|---|"]
    for run, name in (("quadx_waypoints_ppo", "host PyFlyt"), ("quadx_twin_ppo_400k", "twin")):
        rows = _rows_gz(RES / run / "metrics.jsonl.gz")
        cells = []
        for at in (100_000, 200_000, 300_000, 400_000):
            v = [
                r["episode_return"]
                for r in rows
                if abs(r["env_steps"] - at) <= 60_000
                and r["episode_return"] is not None
                and np.isfinite(r["episode_return"])
            ]
            cells.append(f"{np.mean(v):.0f}" if v else "–")
        lines.append(f"| {name} ({run}) | {' | '.join(cells)} |")
    return "\n".join(lines)


@table
def quadx_twin_vs_pyflyt_16() -> str:
    f2 = FIGS / "figure2_seeds.csv"
    _, y = seeds_csv(f2)[("quadx_waypoints", "ours: PPO")]
    at = {k: [float(v) for v in y[:, k // stats.BIN_STEPS - 1]] for k in (100_000, 200_000)}
    twin = finals_of(f2, "quadx_waypoints", "ours: PPO")
    pyf = finals_of(f2, "quadx_waypoints", "ours: PPO (PyFlyt)")[0]
    hs = json.loads((RES / "quadx_waypoints_ppo" / "summary.json").read_text())
    py_at = [curve_at(f2, "quadx_waypoints", "ours: PPO (PyFlyt)", k) for k in (100_000, 200_000)]
    return (
        f"With {len(twin)} seeds on the twin (Figure 2's panel, 1.5M steps; `figure2_seeds.csv`, 5000-step "
        "bins) "
        f"the twin's PPO is at {ci(at[100_000])} / {ci(at[200_000])} at 100k / 200k steps, against the "
        "PyFlyt "
        f"seed's {py_at[0]:.0f} / {py_at[1]:.0f}, and ends level with it (last 10 %: {ci(twin)} vs "
        f"{pyf:.1f}). The twin's learning is slower early in these runs and reaches the same final return; "
        f"whether the single PyFlyt seed was a fast one, {len(twin)} host seeds (about "
        f"{len(twin) * hs['train_seconds'] / 3600:.0f} h of this CPU at its one seed's speed) would tell."
    )


@table
def quadx_figure_panels() -> str:
    q = json.loads((H200 / "quadx_timing.json").read_text())
    t2 = json.loads((FIGS / "figure2_timing.json").read_text())["quadx_waypoints_programs"][0]
    f2 = FIGS / "figure2_seeds.csv"
    runs = int(q["quadx_waypoints_programs"][0]["runs"])
    lines = [
        f"Figure 1's panel ran on one H200 ({q['quadx_waypoints'][0]['wall_seconds']:.0f} s for {runs} "
        "agents, "
        "`figure1_gpu_h200/quadx_timing.json`; docs/results.md). Figure 2's panel (our PPO, 16 seeds, 1 "
        "env per "
        "seed) is one resumable `oc-jax train`; with one env per seed it is bound by 1.5M sequential "
        "steps, so it "
        f"ran on the 2-core CPU: compile {float(t2['compile_seconds']):.0f} s, training "
        f"{float(t2['train_seconds']):.0f} s (`figures_brax_ports/figure2_timing.json`).",
        "",
        "| Figure 2, QuadX-Waypoints | seeds | final return, mean [95 % CI] | IQM [95 % CI] |",
        "|---|---|---|---|",
    ]
    for c, label in (
        ("ours: PPO", "our PPO on the twin"),
        ("ours: PPO (PyFlyt)", "our PPO on PyFlyt (host)"),
        ("SB3 PPO", "SB3 PPO on PyFlyt (host)"),
    ):
        fin = finals_of(f2, "quadx_waypoints", c)
        lines.append(f"| {label} | {len(fin)} | {ci(fin)} | {ci(fin, 'iqm')} |")
    return "\n".join(lines)


@table
def quadx_speed() -> str:
    d = json.loads((RES / "bench_quadx_twin_cpu" / "cpu_bench_quadx_twin_idle.json").read_text())
    m, rows = d["meta"], d["rows"]
    host = next(r for r in rows if r["kind"] == "host")
    lines = [
        f"| row ({m['device']}, jax {m['jax']}, {m['started'][:10]}) | steps/s | compile s | vs host "
        "training "
        "(same run) |",
        "|---|---|---|---|",
        f"| host PyFlyt, {host['num_envs']} env: raw / training | {host['raw_steps_per_s']:.0f} / "
        f"{host['training_steps_per_s']:.0f} | | 1 |",
    ]
    for r in rows:
        if r["kind"] == "twin-raw":
            lines.append(
                f"| twin, raw stepping, {r['seeds']} seeds x {r['num_envs']} envs (fresh per-step resets) | "
                f"{r['raw_sps']:,} | {r['compile_s']:.1f} | {r['x_host_train']:.0f} x |"
            )
        elif r["kind"] == "twin-train":
            agent = "our PPO" if r["algo"] == "ppo" else f"Option-Critic ({r['num_options']} options)"
            lines.append(
                f"| twin, {agent} training (`{r['config']}`), {r['seeds']} seeds x {r['num_envs']} "
                f"env{'s' if r['num_envs'] != 1 else ''}, "
                f"T = {r['horizon']}, minibatches of {r['minibatch']} | {r['train_sps']:,} | "
                f"{r['compile_s']:.1f} | "
                f"{r['x_host_train']:.0f} x |"
            )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ README


def ovp_cpu_job(task: str) -> tuple[str, str]:
    """(physics, CPU model) of the CPU comparison's jobs of `task`, as jobs.log recorded their
    command (`--set physics=...`) and `lscpu`'s model name; NOT_RECORDED / '' where absent."""
    log = OVP_CPU / "jobs.log"
    phys, model = [], []
    if log.is_file():
        job = None
        for ln in log.read_text().splitlines():
            if ln.startswith("== "):
                job = ln[3:]
            elif job and f"_{task}_" in f"{job}_" and ln.startswith("cmd:"):
                m = re.search(r"physics=(\w+)", ln)
                phys.append(m.group(1) if m else NOT_RECORDED)
            elif job and f"_{task}_" in f"{job}_" and "Model name:" in ln:
                model.append(ln.split("Model name:")[1].strip())
    return recorded(phys), (recorded(model) if model else "")


@table
def readme_v5() -> str:
    """The README's rows on Gymnasium's v5 tasks and the QuadX twin, from the committed data."""
    small = SMALL / "figure1_seeds.csv"
    lines = [
        "| task (recorded) | agent, seeds × steps | final return, mean [95 % CI] | hardware (recorded) "
        "| command |",
        "|---|---|---|---|---|",
    ]
    hw = timing_hardware(SMALL / "figure1_timing.json")
    for task, curves in (
        ("inverted_pendulum", ("1 option", "2 options", "4 options")),
        ("walker2d", ("1 option", "2 options", "4 options")),
    ):
        fins = [finals_of(small, task, c) for c in curves]
        cells = cells_of(SMALL / "figure1" / task)
        steps = cells[0][0]["env_steps_per_seed"]
        if hw == NOT_RECORDED and cells[0][0].get("runtime"):  # the cells' own record
            hw = provenance.describe(cells[0][0]["runtime"])
        lines.append(
            f"| {sweep_task(SMALL / 'figure1' / task)} | 1 / 2 / 4 options, "
            f"{len(fins[0])} × {steps // 1000}k "
            f"(Figure 1 `--small`) | {' / '.join(ci(f) for f in fins)} | {hw} | "
            "`python -m experiments.paper.figures figure1 --small` |"
        )
    for name in COMPARE_TASKS:  # the full-size comparison where it has run, else the 8 x 300k row
        full = compare_results(name)
        if full is not None:
            oc = list(COMPARE_AGENTS)[1]
            a, p = agent_finals(full[oc]), agent_finals(full["PPO"])
            hwc = recorded([sweep_hardware(COMPARE / name / sub) for sub in COMPARE_AGENTS.values()])
            hwc += f"; CPU time {compare_cpu_time(name, 'OC')} (OC), {compare_cpu_time(name, 'PPO')} (PPO)"
            t = name.split("-")[0].lower()
            lines.append(
                f"| {sweep_task(COMPARE / name / 'oc')} | 2 options (`oc_mujoco`) vs our PPO, {len(a)} × "
                f"{_steps(int(cells_of(COMPARE / name / 'oc')[0][0]['env_steps_per_seed']))}, final IQM | "
                f"{ci(a, 'iqm', 0)} vs {ci(p, 'iqm', 0)} | {hwc} | "
                f"`oc-jax sweep compare_oc_{t}` / `compare_ppo_{t}` (docs/options.md) |"
            )
            continue
        if name not in ("Hopper-v5", "Walker2d-v5"):
            continue
        task = name.split("-")[0].lower()
        ag = _agents(OVP_CPU, task)
        rem, ppo = agent_finals(ag["OC 2 + remedy"]), agent_finals(ag["PPO"])
        prog = [json.loads(ln) for ln in (OVP_CPU / "programs.jsonl").read_text().splitlines() if ln.strip()]
        hwc = recorded([describe(p) for p in prog if task in str(p.get("task", p.get("env", ""))).lower()])
        phys, model = ovp_cpu_job(task)
        if model:
            hwc = hwc.replace(f"CPU (model {NOT_RECORDED})", f"{model} CPU")
        lines.append(
            f"| {name}, physics {phys} | 2 options + entropy floor vs our PPO, {len(rem)} × 300k, "
            "final IQM | "
            f"{ci(rem, 'iqm', 0)} vs {ci(ppo, 'iqm', 0)} | {hwc} | "
            "`python -m experiments.studies.options_vs_ppo run` (docs/options.md) |"
        )
    twin = RES / "figure1_gpu_h200"
    fins = [_h200_final("quadx_waypoints", c) for c in ("1 option", "2 options")]
    dev = (twin / "device.txt").read_text().split()
    lines.append(
        f"| QuadX-Waypoints (JAX twin) | 1 / 2 options, {fins[0]['n']} × 1.5M | "
        f"{' / '.join(_summary_ci(r, 'mean') for r in fins)} (CIs as the run's summary recorded them) | "
        f"{' '.join(dev[2:])}, jax {dev[0]} | `bash experiments/gpu/quadx.sh fig1 DIR` |"
    )
    return "\n".join(lines)  # our PPO on the twin: a Figure 2 row of readme_results


@table
def readme_brax_ports() -> str:
    """The README's rows measured on brax's MJX ports (their own commands; not the v5 configs)."""
    lines = [
        "| brax port | agent, seeds | final return, mean [95 % CI] | hardware (recorded) |",
        "|---|---|---|---|",
    ]
    hw = h200_hardware()
    for task in ("inverted_pendulum", "walker2d"):
        rs = [_h200_final(task, c) for c in ("1 option", "2 options", "4 options")]
        lines.append(
            f"| `{task}` | 1 / 2 / 4 options, {rs[0]['n']} (CIs as the run's summary recorded them) | "
            f"{' / '.join(_summary_ci(r, 'mean') for r in rs)} | {hw} |"
        )
    f2 = FIGS / "figure2_seeds.csv"
    fin = finals_of(f2, "walker2d", "ours: PPO")
    lines.append(
        f"| `walker2d` | our PPO, {len(fin)} | {ci(fin)} | "
        f"{timing_hardware(FIGS / 'figure2_timing.json', 'walker2d')} |"
    )
    a = json.loads((ABL / "ablation.json").read_text())
    row = {r["label"]: agent_finals({"final": r["final"]}) for r in a["rows"]}
    lines.append(
        f"| `walker2d` | 2 options + every PPO technique vs PPO, {a['seeds']}, 1M | "
        f"{ci(row['+ global clip, anneal'], 'mean', 0)} vs {ci(row['PPO'], 'mean', 0)} | "
        f"{a['device']}, jax {a.get('jax', NOT_RECORDED)} |"
    )
    for task in ("walker2d", "hopper"):
        ag = _agents(OVP, task)
        oc2, ppo = agent_finals(ag["OC 2"]), agent_finals(ag["PPO"])
        lines.append(
            f"| `{task}` | 2 options (`oc_mujoco`) vs our PPO, {len(oc2)}, 1M, final IQM | "
            f"{ci(oc2, 'iqm', 0)} vs {ci(ppo, 'iqm', 0)} | {_ovp_hardware()} |"
        )
    return "\n".join(lines)


@table
def readme_engines() -> str:
    """The README's engine sentence: the idle runs of `bench engines` (engines_cpu.jsonl)."""
    raw = [
        r[-1]["native_1thread_over_mjx"] for r in _engine_runs("raw") if "native_1thread_over_mjx" in r[-1]
    ]
    tr = [next(r for r in run if "ratio" in r) for run in _engine_runs("train")]
    nm = [r["native_over_mjx"] for r in tr if r.get("native_over_mjx")]
    nh = [r["native_over_host"] for r in tr if r.get("native_over_host")]
    return (
        "On a CPU, `physics: auto` steps Gymnasium's tasks with MuJoCo's C engine from inside the compiled "
        "program (one batched callback, the float64 state carried losslessly): in the idle runs of "
        f"`python -m experiments.bench engines` on a 2-core CPU, Walker2d-v5 steps {_span(raw, 1)}x faster "
        "than "
        f"on MJX and 2-option training runs {_span(nm, 1)}x the MJX path and {_span(nh, 1)}x the host "
        "gymnasium "
        "path, which steps the same physics ([docs/benchmarks.md](docs/benchmarks.md#physics-engines))."
    )


@table
def readme_quadx_transfer() -> str:
    """quadx_transfer/quadx_transfer.json: each trained agent evaluated in both simulators (mean [95 % CI]
    as the script recorded them); the training run's steps and machine from its summary.json."""
    rows = json.loads((RES / "quadx_transfer" / "quadx_transfer.json").read_text())["rows"]
    lines = [
        "| trained on (run, as recorded) | episodes | return in PyFlyt | return on the twin "
        "| waypoints / episode (PyFlyt / twin) |",
        "|---|---|---|---|---|",
    ]
    for run in dict.fromkeys(r["run"] for r in rows):
        by = {r["eval_env"].startswith("pyflyt:"): r for r in rows if r["run"] == run}
        s = json.loads((REPO / run / "summary.json").read_text())
        where = "PyFlyt" if str(s.get("env", "")).startswith("pyflyt:") else "the twin"
        ret = [
            f"{num(r['return']['mean'])} [{num(r['return']['ci95'][0])}, {num(r['return']['ci95'][1])}]"
            for r in (by[True], by[False])
        ]
        lines.append(
            f"| {where}, {int(s['env_steps_per_seed']):,} env steps (`{run.split('/')[-1]}`; "
            f"{describe(s)}) | "
            f"{by[True]['episodes']} / {by[False]['episodes']} | {ret[0]} | {ret[1]} | "
            f"{by[True]['waypoints']['mean']:.2f} / {by[False]['waypoints']['mean']:.2f} |"
        )
    return "\n".join(lines)


def _ovp_hardware() -> str:
    """options_vs_ppo/device.txt: the GPU's name, then 'JAX_VERSION [devices]' (as the script wrote it)."""
    d = OVP / "device.txt"
    if not d.is_file():
        return NOT_RECORDED
    name, _, rest = d.read_text().partition("\n")
    return f"{name.strip()}, jax {rest.split()[0]}" if rest.split() else name.strip()


# ------------------------------------------------- options.md: the termination-remedy search's result

CSEARCH = RES / "collapse_search"


@table
def collapse_search_result() -> str:
    """The search's table (experiments/studies/collapse_search.py's rule and markdown) recomputed from
    the committed cells of both tasks."""
    from experiments.studies import collapse_search as cs

    return cs.markdown(cs.select([CSEARCH / "Hopper-v5", CSEARCH / "Walker2d-v5"])).rstrip("\n")


TABLES["collapse_search_cpu_time"] = lambda: figures_v5_cpu_time(CSEARCH / "cpu_time.jsonl")


# ------------------------------------------- options.md, README: the full-size comparison on the CPU

COMPARE = RES / "compare_v5_full"  # <Task>/ppo and <Task>/oc: the sweeps of configs/sweeps/compare_*
COMPARE_TASKS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5")
COMPARE_AGENTS = {"PPO": "ppo", "OC 2 (oc_mujoco)": "oc"}  # table label: sweep folder
# follow-ups, not picks of the search's rule: a row where the task's folder is committed whole
COMPARE_FOLLOW_UPS = {"OC 2 + rate prior 10 (follow-up)": "oc_rate"}  # compare_oc_rate_<task>


def _sweep_done(d: Path) -> bool:
    """Whether sweep folder `d` is committed whole: its table and every cell's summary."""
    cells = sorted((d / "cells").glob("*"))
    return (d / "cells.csv").is_file() and bool(cells) and all((c / "summary.json").is_file() for c in cells)


@cache
def compare_results(task: str) -> dict[str, dict[str, Any]] | None:
    """One task's comparison (options_vs_ppo's per-agent results: finals, P(> PPO), option
    statistics) recomputed from the committed cells of its two sweeps; None while either is not
    committed whole (every cell finished)."""
    from experiments.studies import collapse_search as cs

    d = COMPARE / task
    if not all(_sweep_done(d / sub) for sub in COMPARE_AGENTS.values()):
        return None
    agents = {label: d / sub for label, sub in COMPARE_AGENTS.items() if label != "PPO"}
    agents |= {label: d / sub for label, sub in COMPARE_FOLLOW_UPS.items() if _sweep_done(d / sub)}
    return cs.results(d / COMPARE_AGENTS["PPO"], agents)["agents"]


def compare_cpu_time(task: str, agent: str) -> str:
    """One job's CPU time from the comparison's cpu_time.jsonl rows whose panel starts with
    `task agent` ('≥ ...' where a part of the job has no report, a panel that says it was lost)."""
    path = COMPARE / "cpu_time.jsonl"
    rows = [r for r in jsonl(path) if r["panel"].startswith(f"{task} {agent}")] if path.is_file() else []
    if not rows:
        return NOT_RECORDED
    cpu = sum(r["user_s"] + r["sys_s"] for r in rows) / 60
    return f"{'≥ ' if any('lost' in r['panel'] for r in rows) else ''}{cpu:.1f} CPU-min"


@table
def compare_v5_full() -> str:
    """The full-size comparison: per task, PPO and the option agent from their committed cells, the
    hardware the cells recorded; a task whose sweeps are not committed yet says so."""
    lines = [OVP_HEADER[0] + " hardware (recorded) |", OVP_HEADER[1] + "---|"]
    for name in COMPARE_TASKS:
        res = compare_results(name)
        if res is None:
            lines.append(f"| {name} | not run to the end yet | – | – | – | – | – | – | – | – |")
            continue
        subs = list(COMPARE_AGENTS.values()) + [s for a, s in COMPARE_FOLLOW_UPS.items() if a in res]
        hw = recorded([sweep_hardware(COMPARE / name / sub) for sub in subs])
        rows = _ovp_task(name, res, list(COMPARE_AGENTS) + list(COMPARE_FOLLOW_UPS))
        lines += [f"{ln} {hw} |" for ln in rows]
    return "\n".join(lines)


@table
def compare_v5_full_summary() -> str:
    """The comparison against its targets: tasks where the option agent's IQM is at least PPO's, where
    its CI is not below PPO's (its upper end, as the table prints it, at least PPO's lower end), and
    where its options are distinct in at least 12 of 16 seeds."""
    done = [(name, compare_results(name)) for name in COMPARE_TASKS]
    done = [(n, r) for n, r in done if r is not None]
    if not done:
        return "No task's two sweeps are committed yet."
    oc = list(COMPARE_AGENTS)[1]
    ge, not_below, distinct = [], [], []
    for name, r in done:
        a, p = agent_finals(r[oc]), agent_finals(r["PPO"])
        if point(a, "iqm") >= point(p, "iqm"):
            ge.append(name)
        if np.median(_draws(tuple(a), "iqm")[:, 1]) >= np.median(_draws(tuple(p), "iqm")[:, 0]):
            not_below.append(name)
        o = r[oc].get("options") or {}
        if o and o["distinct_seeds"] >= 12 * o["seeds"] / 16:
            distinct.append(name)
    n = len(done)
    names = lambda xs: ", ".join(xs) or "none"  # noqa: E731
    return (f"Of the {n} task(s) run to the end ({names([d for d, _ in done])}): the option agent's "
            f"final IQM is at least PPO's on {len(ge)} ({names(ge)}); its CI is not below PPO's on "
            f"{len(not_below)} ({names(not_below)}); its options are distinct in at least 12 of 16 "
            f"seeds on {len(distinct)} ({names(distinct)}).")


# ------------------------------------------------------------ README: the test command's time

SUITE_TIME = RES / "suite_time" / "rows.jsonl"  # experiments/paper/suite_time.py


@table
def readme_suite_time() -> str:
    """The README's sentence on how long the test command took from a fresh clone (the last row)."""
    rows = jsonl(SUITE_TIME) if SUITE_TIME.is_file() else []
    if not rows:
        return "How long the suite takes from a fresh clone is not recorded yet."
    r = rows[-1]
    m, sec = divmod(round(r["wall_s"]), 60)
    return (f"From a fresh clone at {r['commit']} on {provenance.describe(r.get('runtime'))}, "
            f"`{r['command']}` took {m} min {sec} s ({r['user_s'] / 60:.0f} CPU-min user time; "
            f"{r['passed']} passed, {r['skipped']} skipped, {r['failed']} failed), beside {r['beside']} "
            "(`python -m experiments.paper.suite_time` records it).")


TABLES["compare_v5_full_cpu_time"] = lambda: (figures_v5_cpu_time(COMPARE / "cpu_time.jsonl")
                                              if (COMPARE / "cpu_time.jsonl").is_file()
                                              else "No job of the comparison has finished yet.")


# ------------------------------------------- options.md: the comparison's sweeps on MJX (a GPU)

COMPARE_MJX = RES / "compare_mjx"  # device_calls.jsonl (the run tool's replies) and each call's log


@table
def compare_mjx_rate() -> str:
    """How fast the comparison's PPO sweep ran on MJX on a GPU, from the progress log of its last
    call (the tqdm line's `sps`, over all 16 seeds) and the device the call recorded, against the
    same spec's C-engine sweep on the CPU (its cells.csv)."""
    calls = [c for c in jsonl(COMPARE_MJX / "device_calls.jsonl") if c.get("device")]
    log = (COMPARE_MJX / "compare_ppo_hopper_mjx_call3.log").read_text().replace("\r", "\n")
    bars = re.findall(r" x(\d+):.*?(\d+)k/(\d+)k \[[^]]*?(\d+)step/s, ret=[-\d.]+, sps=(\d+)\]", log)
    seeds, done_k, total_k, per_seed, sps = (int(x) for x in bars[-1])
    with open(COMPARE / "Hopper-v5" / "ppo" / "cells.csv") as f:
        cpu = [float(r["steps_per_second"]) for r in csv.DictReader(f)]
    cpu_hw = sweep_hardware(COMPARE / "Hopper-v5" / "ppo")
    envs = int(cells_of(COMPARE / "Hopper-v5" / "ppo")[0][1]["num_envs"])  # a cell's config
    gpu = calls[-1]["device"].split(" (")[0]
    jax = calls[-1]["jax"].split()[0]
    hours = total_k * 1000 * seeds / sps / 3600
    return (f"`oc-jax sweep compare_ppo_hopper --set physics=mjx` ran on one {gpu} (jax {jax}) in "
            f"{len(calls)} calls of at most 10 minutes, resuming from its checkpoints, and stopped at "
            f"{done_k}k of {total_k}k steps per seed: it trained at {sps} env steps/s over its {seeds} seeds "
            f"({per_seed} per seed), so the sweep alone needs about {hours:.1f} GPU-hours. The same spec "
            f"on MuJoCo's C engine ran at {max(cpu):.0f} env steps/s on {cpu_hw}, beside other jobs. "
            f"The spec's layout is PPO's CPU layout, {envs} envs per seed ({envs * seeds} in all); a "
            "GPU layout with more envs per seed would be another experiment "
            "(`experiments/results/compare_mjx/`).")


# --------------------------------------------------------------------------------------------- CLI


@cache
def generate(name: str) -> str:
    """TABLES[name]() computed once per process (the docs and the test share it)."""
    return TABLES[name]()


def render(text: str, only: set[str] | None = None) -> tuple[str, list[str]]:
    """text with every generated region rewritten -> (new text, names of the regions it holds)."""
    names: list[str] = []

    def sub(m: re.Match) -> str:
        name = m.group(2)
        if name not in TABLES:
            raise KeyError(f"unknown table '{name}' (known: {', '.join(TABLES)})")
        names.append(name)
        if only is not None and name not in only:
            return m.group(0)
        return f"{m.group(1)}{generate(name)}\n{m.group(4)}"

    return REGION.sub(sub, text), names


def stale(repo: Path = REPO) -> dict[str, list[str]]:
    """{doc: unified diff lines} for every doc whose generated regions differ from the data."""
    out = {}
    for doc in DOCS:
        path = repo / doc
        if not path.is_file():
            continue
        old = path.read_text()
        new, _ = render(old)
        if new != old:
            out[doc] = list(
                difflib.unified_diff(
                    old.splitlines(), new.splitlines(), doc, doc + " (generated)", lineterm="", n=0
                )
            )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.paper.tables", description=__doc__.splitlines()[0]
    )
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if a generated table differs")
    p.add_argument("--list", action="store_true", help="print each table's name and the doc holding it")
    a = p.parse_args(argv)
    if a.list:
        for doc in DOCS:
            if (REPO / doc).is_file():
                for name in render((REPO / doc).read_text(), only=set())[1]:
                    print(f"{name}\t{doc}")
        return 0
    diffs = stale()
    if a.check:
        for lines in diffs.values():
            print("\n".join(lines))
        if diffs:
            print(
                f"stale tables in: {', '.join(diffs)} (python -m experiments.paper.tables rewrites them)",
                file=sys.stderr,
            )
        return 1 if diffs else 0
    for doc in diffs:
        path = REPO / doc
        new, _ = render(path.read_text())
        folders.rewrite_tracked(path, new)  # a doc under version control, edited in place
        print(f"rewrote {doc}")
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "tables"))

