"""The README's results table and the docs' headline tables against the committed data.

The one definition of "final" (README): each seed's mean binned return over the last 10 % of
training (`oc_jax.report.stats.final_returns`), then the mean (or IQM) over seeds with a 95 %
percentile bootstrap CI (`stats.summarize`). Each checked table cell is recomputed here from the
committed per-seed data (`figureK_seeds.csv`, `ablation.json`, `options_vs_ppo.json`; P(> PPO)
from the committed finals of both agents): the mean or
IQM must match to the printed digit; a CI endpoint to within 10 % of the interval's width (the
bootstrap's resampling noise: the same resamples are not drawn by every scipy version).

The headline Figure 1 (experiments/results/figure1_gpu_h200) has no per-seed file: its per-cell
metrics were not committed. Its means are recomputed from the committed mean curves (the mean
over seeds of per-seed finals is the final of the mean curve when every seed has every bin), and
its CIs are checked against its committed summary (`figure1_final.csv`).
"""

import csv
import json
import re
from collections import defaultdict
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from oc_jax.report import stats

REPO = Path(__file__).resolve().parents[1]
RES = REPO / "experiments/results"
CELL = re.compile(r"(−?-?[\d.]+) \[(−?-?[\d.]+), (−?-?[\d.]+)\]")


def _num(s: str) -> float:
    return float(s.replace("−", "-"))


@cache
def _seeds_csv(path: Path) -> dict[tuple[str, str], np.ndarray]:
    """figureK_seeds.csv -> {(task, curve): binned returns [seeds, bins]}."""
    by: dict = defaultdict(lambda: defaultdict(dict))
    with open(path) as f:
        for r in csv.DictReader(f):
            v = float(r["return"]) if r["return"] not in ("", "nan") else np.nan
            by[(r["task"], r["curve"])][r["seed"]][int(r["env_steps"])] = v
    out = {}
    for k, seeds in by.items():
        steps = sorted(next(iter(seeds.values())))
        out[k] = np.array([[seeds[s].get(t, np.nan) for t in steps] for s in sorted(seeds)])
    return out


def from_seeds(fig: str, task: str, curve: str, stat: str = "mean") -> tuple[float, float, float]:
    s = stats.summarize(stats.final_returns(_seeds_csv(RES / "figures" / f"{fig}_seeds.csv")[(task, curve)]))
    return s[stat], s[f"{stat}_lo"], s[f"{stat}_hi"]


def from_finals(finals: list[float], stat: str = "mean") -> tuple[float, float, float]:
    s = stats.summarize(finals)
    return s[stat], s[f"{stat}_lo"], s[f"{stat}_hi"]


def ablation(label: str) -> tuple[float, float, float]:
    rows = json.loads((RES / "ablation_walker2d_h100/ablation.json").read_text())["rows"]
    return from_finals(next(r["final"] for r in rows if r["label"] == label))


def options_vs_ppo(task: str, agent: str) -> tuple[float, float, float]:
    a = json.loads((RES / "options_vs_ppo/options_vs_ppo.json").read_text())[task]["agents"][agent]
    return from_finals(a["final"], "iqm")


def options_vs_ppo_cpu(task: str, agent: str) -> tuple[float, float, float]:
    """The CPU comparison (Gymnasium v5 tasks, MuJoCo C, 8 seeds x 300k): an agent's final IQM."""
    a = json.loads((RES / "options_vs_ppo_cpu/options_vs_ppo.json").read_text())[task]["agents"]
    return from_finals(a[agent]["final"], "iqm")


def poi_cpu(task: str, agent: str) -> tuple[float, float, float]:
    """P(agent > PPO) and its bootstrap CI, recomputed from both agents' committed finals."""
    from experiments.studies.options_vs_ppo import poi_ci, probability_of_improvement

    a = json.loads((RES / "options_vs_ppo_cpu/options_vs_ppo.json").read_text())[task]["agents"]
    x, y = np.array(a[agent]["final"]), np.array(a["PPO"]["final"])
    return (probability_of_improvement(x, y), *poi_ci(x, y, n_resamples=stats.N_RESAMPLES))


CPU_TASKS = [("Hopper-v5", "hopper"), ("Walker2d-v5", "walker2d")]
HEADLINE = RES / "figure1_gpu_h200"


def headline(task: str, curve: str, stat: str = "mean") -> tuple[float, float, float]:
    """The headline Figure 1 cell: its committed summary, whose mean is rechecked against the
    committed mean curve (last 10 % of bins, every seed present)."""
    with open(HEADLINE / "figure1_final.csv") as f:
        row = next(r for r in csv.DictReader(f) if (r["task"], r["curve"]) == (task, curve))
    with open(HEADLINE / "figure1_curves.csv") as f:
        curve_rows = [r for r in csv.DictReader(f) if (r["task"], r["curve"]) == (task, curve)]
    y = np.array([float(r["mean"]) for r in curve_rows])
    k = max(1, int(round(0.1 * len(y))))
    assert {r["n_seeds"] for r in curve_rows[-k:]} == {row["n"]}
    assert abs(y[-k:].mean() - float(row["mean"])) < 0.051, (task, curve)
    return float(row[stat]), float(row[f"{stat}_lo"]), float(row[f"{stat}_hi"])


# (doc, a substring naming the line, the cells "x [lo, hi]" on it in order: their sources)
CHECKS = [
    ("README.md", "| InvertedPendulum (brax port) | 1 / 2 / 4 options (32 seeds)",
     [headline("inverted_pendulum", c) for c in ("1 option", "2 options", "4 options")]),
    ("README.md", "| Walker2d (brax port) | 1 / 2 / 4 options (32 seeds)",
     [headline("walker2d", c) for c in ("1 option", "2 options", "4 options")]),
    ("README.md", "| QuadX-Waypoints (twin) | 1 / 2 options (16 seeds)",
     [headline("quadx_waypoints", c) for c in ("1 option", "2 options")]),
    ("README.md", "| Walker2d (brax port) | our PPO (16 seeds",
     [from_seeds("figure2", "walker2d", "ours: PPO"), from_seeds("figure2", "walker2d", "SB3 PPO")]),
    ("README.md", "| Walker2d (brax port) | 2 options + PPO's techniques",
     [ablation("+ global clip, anneal"), ablation("PPO")]),
    ("README.md", "| QuadX-Waypoints (twin) | our PPO (16 seeds",
     [from_seeds("figure2", "quadx_waypoints", "ours: PPO")]),
    ("README.md", "| Walker2d / Hopper | 2 options vs our PPO, final IQM",
     [options_vs_ppo("walker2d", "OC 2"), options_vs_ppo("walker2d", "PPO"),
      options_vs_ppo("hopper", "OC 2"), options_vs_ppo("hopper", "PPO"),
      options_vs_ppo_cpu("walker2d", "OC 2 + remedy"), options_vs_ppo_cpu("walker2d", "PPO"),
      options_vs_ppo_cpu("hopper", "OC 2 + remedy"), options_vs_ppo_cpu("hopper", "PPO")]),
    *[("docs/options.md", f"| {env} | PPO |", [options_vs_ppo_cpu(task, "PPO")])
      for env, task in CPU_TASKS],
    *[("docs/options.md", f"| {env} | {agent} |", [options_vs_ppo_cpu(task, agent), poi_cpu(task, agent)])
      for env, task in CPU_TASKS for agent in ("paper OC 2", "OC 2 + remedy")],
    *[("docs/results.md", f"| {name} | {k} |", [headline(task, c), headline(task, c, "iqm")],
       "mean at 100k / 250k steps")
      for name, task in (("InvertedPendulum", "inverted_pendulum"), ("Walker2d", "walker2d"))
      for k, c in (("1", "1 option"), ("2", "2 options"), ("4", "4 options"))],
    *[("docs/results.md", f"| {name} | {k} |", [from_seeds("figure1", task, c),
                                                from_seeds("figure1", task, c, "iqm")],
       "mean at 100k / 200k steps")
      for name, task in (("InvertedPendulum", "inverted_pendulum"), ("Walker2d", "walker2d"))
      for k, c in (("1", "1 option"), ("2", "2 options"), ("4", "4 options"))],
    *[("docs/results.md", f"| {row} | – |", [from_seeds("figure2", task, c),
                                             from_seeds("figure2", task, c, "iqm")],
       "mean at 100k / 200k steps")
      for row, task, c in (("Walker2d, our PPO (Figure 2)", "walker2d", "ours: PPO"),
                           ("Walker2d, SB3 PPO (Figure 2, CPU)", "walker2d", "SB3 PPO"),
                           ("InvertedPendulum, our PPO (Figure 2)", "inverted_pendulum", "ours: PPO"),
                           ("QuadX-Waypoints (twin), our PPO (Figure 2, CPU)", "quadx_waypoints",
                            "ours: PPO"))],
    ("docs/results.md", "| 1 |", [headline("quadx_waypoints", "1 option"),
                                  headline("quadx_waypoints", "1 option", "iqm")], "final (last 10 %)"),
    ("docs/results.md", "| 2 |", [headline("quadx_waypoints", "2 options"),
                                  headline("quadx_waypoints", "2 options", "iqm")], "final (last 10 %)"),
]


def _line(doc: str, key: str, table: str | None = None) -> str:
    """The one line starting with `key` (in the table whose header contains `table`)."""
    lines = (REPO / doc).read_text().splitlines()
    if table is not None:
        start = next(i for i, ln in enumerate(lines) if ln.startswith("|") and table in ln)
        end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
        lines = lines[start:end]
    found = [ln for ln in lines if ln.startswith(key)]
    assert len(found) == 1, f"{doc}: {len(found)} lines start with {key!r}"
    return found[0]


def _digits(s: str) -> float:
    """The rounding step of a printed number: 0.1 for '987.8', 1 for '3057'."""
    return 10.0 ** -len(s.split(".")[1]) if "." in s else 1.0


CHECKS = [c if len(c) == 4 else (*c, None) for c in CHECKS]


@pytest.mark.parametrize("doc,key,expected,table", CHECKS,
                         ids=[f"{d}:{t or ''}:{k[:40]}" for d, k, _, t in CHECKS])
def test_table_cells_match_the_committed_data(doc, key, expected, table):
    errors = cell_errors(_line(doc, key, table), expected)
    assert not errors, f"{doc} {key}: " + "; ".join(errors)


def cell_errors(line: str, expected: list[tuple[float, float, float]]) -> list[str]:
    cells = CELL.findall(line)
    if len(cells) < len(expected):
        return [f"{len(cells)} cells, {len(expected)} expected"]
    errors = []
    for (m, lo, hi), (e_m, e_lo, e_hi) in zip(cells, expected):
        step = _digits(m)
        if abs(_num(m) - e_m) > step / 2 + 1e-6:
            errors.append(f"{m} vs recomputed {e_m:.2f}")
        tol = 0.1 * max(e_hi - e_lo, 0.0) + step / 2 + 1e-6
        if abs(_num(lo) - e_lo) > tol or abs(_num(hi) - e_hi) > tol:
            errors.append(f"[{lo}, {hi}] vs recomputed [{e_lo:.2f}, {e_hi:.2f}]")
    return errors


def test_the_check_fails_on_a_wrong_number():
    """The README's former QuadX row (the last bin's values, not the last-10 % finals) fails."""
    old = "| QuadX-Waypoints (twin) | 1 / 2 options (16 seeds) | 64.9 [46.6, 83.3] / 74.9 [55.0, 94.9] |"
    expected = [headline("quadx_waypoints", c) for c in ("1 option", "2 options")]
    assert len(cell_errors(old, expected)) == 4  # both means and both intervals
    assert cell_errors(old.replace("64.9 [46.6, 83.3] / 74.9 [55.0, 94.9]",
                                   "58.0 [37.8, 73.0] / 67.6 [54.1, 82.5]"), expected) == []


def _pendulum_row(curve: str) -> list[str]:
    """Figure 2's pendulum seeds -> the cells of docs/options.md's late-dips table: median first
    bin >= 950, seeds holding >= 950 from their first crossing, >= 950 over the second half, final
    >= 950, final IQM, worst seed's final."""
    y = _seeds_csv(RES / "figures/figure2_seeds.csv")[("inverted_pendulum", curve)]
    steps = 5000 * np.arange(1, y.shape[1] + 1)
    first, holds = [], 0
    for row in y:
        ok = np.flatnonzero(np.nan_to_num(row, nan=-1.0) >= 950)
        first.append(steps[ok[0]] if len(ok) else np.inf)
        holds += int(len(ok) > 0 and np.all(row[ok[0]:] >= 950))
    late = int(np.all(y[:, y.shape[1] // 2:] >= 950, axis=1).sum())
    fin = stats.final_returns(y)
    n = len(y)
    return [f"{np.median(first) / 1000:.0f}k", f"{holds}/{n}", f"{late}/{n}",
            f"{int((fin >= 950).sum())}/{n}", f"{float(stats.iqm(fin)):.1f}", f"{fin.min():.1f}"]


@pytest.mark.parametrize("key,curve", [("| Figure 2 (64 × 32", "ours: PPO"),
                                       ("| SB3 PPO, InvertedPendulum-v5 (Figure 2)", "SB3 PPO")])
def test_options_late_dips_rows_match_figure2s_seeds(key, curve):
    cells = [c.strip().strip("*") for c in _line("docs/options.md", key).split("|")[2:-1]]
    assert cells == _pendulum_row(curve)
