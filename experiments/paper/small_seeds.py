"""How many seeds the `--small` figures need so that their ordering does not hinge on the last bits.

A `--small` run of S env steps has the config and keys of the first S steps of the full-size run
(nothing in the Figure 1 configs depends on total_steps); bit for bit the two part once the last
bits differ (another batch of seeds rounds differently), so the full-size Figure 1's per-seed curves
(figure1_seeds.csv) are draws from the distribution a small run samples. A small run's final
return for a seed is its mean 5000-step-binned return over the last 10 % of S. Two machines whose
floating point differs give each seed's run another draw from its distribution once the runs part,
so the question is how often k new seeds order the curves as all the seeds do: for each task and k,
this draws `--draws` bootstrap sets of k seeds (drawn with replacement from the data's seeds, so k
may reach the seed count without the draws collapsing onto the data; the same seeds for every
curve, as a small run of seeds 0..k-1 has) and counts the draws whose ordering of the curves' means
equals the full seed set's.

    python -m experiments.paper.small_seeds [--seeds-csv experiments/results/figures/figure1_seeds.csv]
        [--steps inverted_pendulum=150000 walker2d=100000] [--out DIR]

Writes OUT/small_seeds.json (per task: S, the full-seed ordering, P(same ordering) per k) and prints
the table.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from oc_jax.boundary import run_main
from oc_jax.run.folders import write_text

ROOT = Path(__file__).resolve().parents[2]
SMALL_STEPS = {"inverted_pendulum": 150_000, "walker2d": 100_000}


def small_finals(rows: list[dict], steps: int) -> dict[str, dict[int, float]]:
    """{curve: {seed: mean binned return over the bins ending in (0.9 S, S]}} of one task."""
    lo = 0.9 * steps
    acc: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        x = float(r["env_steps"])
        if lo < x <= steps and r["return"] not in ("", "nan"):
            acc[r["curve"]][int(r["seed"])].append(float(r["return"]))
    return {c: {s: float(np.mean(v)) for s, v in by.items()} for c, by in acc.items()}


def order_agreement(finals: dict[str, dict[int, float]], ks: list[int], draws: int,
                    seed: int = 0) -> tuple[list[str], dict[int, float]]:
    """(the curves ordered by their all-seed means, best first; {k: share of k-seed subsets whose
    means order the curves the same way})."""
    curves = sorted(finals)
    seeds = sorted(set.intersection(*(set(finals[c]) for c in curves)))
    x = np.array([[finals[c][s] for s in seeds] for c in curves])  # [curves, seeds]
    full = tuple(np.argsort(-x.mean(axis=1), kind="stable"))
    rng = np.random.default_rng(seed)
    out = {}
    for k in ks:
        if k > len(seeds):
            continue
        same = 0
        for _ in range(draws):
            pick = rng.choice(len(seeds), size=k, replace=True)
            same += tuple(np.argsort(-x[:, pick].mean(axis=1), kind="stable")) == full
        out[k] = same / draws
    return [curves[i] for i in full], out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds-csv", default=str(ROOT / "experiments/results/figures/figure1_seeds.csv"))
    p.add_argument("--steps", nargs="+", default=[f"{k}={v}" for k, v in SMALL_STEPS.items()],
                   metavar="TASK=STEPS")
    p.add_argument("--ks", nargs="+", type=int, default=[2, 4, 8, 12, 16])
    p.add_argument("--draws", type=int, default=4000)
    p.add_argument("--out", default=str(ROOT / "experiments/results/small_seeds"))
    a = p.parse_args(argv)
    src = Path(a.seeds_csv)
    if not src.is_file():
        raise SystemExit(f"small_seeds: --seeds-csv '{src}': no such file (a figure1_seeds.csv of "
                         "python -m experiments.paper.figures figure1)")
    steps = {}
    for item in a.steps:
        task, _, v = item.partition("=")
        if not v.isdigit() or int(v) <= 0:
            raise SystemExit(f"small_seeds: --steps '{item}': must be TASK=STEPS with STEPS > 0")
        steps[task] = int(v)
    with open(src, newline="") as f:
        rows = list(csv.DictReader(f))
    result = {"source": str(src.relative_to(ROOT) if src.is_relative_to(ROOT) else src),
              "draws": a.draws, "tasks": {}}
    lines = ["| task | small steps | seeds in the data | ordering (all seeds) | "
             + " | ".join(f"P(same), {k} seeds" for k in a.ks) + " |",
             "|---|---|---|---|" + "---|" * len(a.ks)]
    for task, s in steps.items():
        finals = small_finals([r for r in rows if r["task"] == task], s)
        if len(finals) < 2:
            continue
        order, agree = order_agreement(finals, a.ks, a.draws)
        n = min(len(v) for v in finals.values())
        result["tasks"][task] = {"steps": s, "seeds": n, "order": order,
                                 "p_same_order": {str(k): v for k, v in agree.items()}}
        lines.append(f"| {task} | {s} | {n} | {' > '.join(order)} | "
                     + " | ".join(f"{agree[k]:.2f}" if k in agree else "–" for k in a.ks) + " |")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "small_seeds.json", json.dumps(result, indent=2) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, "small_seeds"))
