"""PPO on InvertedPendulum: how fast each seed reaches a return of 950, and whether it stays there.

Reads run folders (`oc-jax train --seeds N`: one metrics.jsonl with a `seed` column), sweep folders
(`oc-jax sweep`: one group per grid setting) and Stable-Baselines3 folders written by
experiments/paper/sb3_ppo.py (`<dir>/seed=S/metrics.jsonl`), bins every seed's curve at 5000 env steps
(`oc_jax.report.stats.bin_curve`, the figures' binning) and reports per group:

* first >= 950: the first bin (right edge, env steps per seed) whose binned return is >= 950, per
  seed; the median over seeds (a seed that never gets there counts as +inf);
* holds >= 950: seeds whose every bin from their first crossing to the end is >= 950 (strict: one
  bin below 950 after an early crossing counts as a dip);
* late >= 950: seeds whose every bin over the second half of training is >= 950 ("stays >= 950 to
  the end");
* final >= 950: seeds whose mean binned return over the last 10 % of training is >= 950;
* final IQM over seeds.

    python -m experiments.studies.ppo_pendulum DIR [DIR ...] [--threshold 950] [--out table.md] [--export D]

The measurements behind docs/options.md ("The PPO baseline") are the sweeps listed there.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from oc_jax.report.stats import binned_seeds, final_returns, iqm
from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]

THRESHOLD = 950.0


def milestones(curves: dict[int, np.ndarray], edges: np.ndarray,
               threshold: float = THRESHOLD) -> dict[str, Any]:
    """{seed: binned return [B]}, bin right edges [B] -> the per-group milestones (see module doc)."""
    seeds = sorted(curves)
    first, holds, late = [], [], []
    half = len(edges) // 2
    for s in seeds:
        y = curves[s]
        late.append(bool(np.all(np.isfinite(y[half:]) & (y[half:] >= threshold))))
        hit = np.nonzero(np.isfinite(y) & (y >= threshold))[0]
        if len(hit) == 0:
            first.append(math.inf)
            holds.append(False)
            continue
        first.append(float(edges[hit[0]]))
        holds.append(bool(np.all(y[hit[0]:] >= threshold)))
    y = np.stack([curves[s] for s in seeds]) if seeds else np.zeros((0, len(edges)))
    finals = final_returns(y) if seeds else np.zeros(0)
    return {
        "seeds": len(seeds),
        "first": dict(zip(seeds, first)),
        "median_first": float(np.median(first)) if seeds else math.nan,
        "holds": int(sum(holds)),
        "late": int(sum(late)),
        "final_ok": int(np.sum(finals >= threshold)),
        "final_iqm": float(iqm(finals)) if seeds else math.nan,
        "final_min": float(np.min(finals)) if seeds else math.nan,
        "total_steps": int(edges[-1]) if len(edges) else 0,
    }


KEEP = ("seed", "env_steps", "episode_return", "episodes")  # the columns the milestones need


def _read_jsonl(path: Path) -> list[dict[str, Any]]:
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def groups_of(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """A run, sweep or SB3 folder, or a `--export`ed .jsonl.gz -> {label: metric rows (several seeds)}."""
    if folder.is_file() and folder.name.endswith(".jsonl.gz"):
        return {folder.name[:-len(".jsonl.gz")]: _read_jsonl(folder)}
    if (folder / "sweep.yaml").exists():
        from oc_jax.report.sweeps import curves

        return {f"{folder.name} {k}".strip(): v for k, v in curves(folder).items()}
    if (folder / "metrics.jsonl").exists():
        return {folder.name: _read_jsonl(folder / "metrics.jsonl")}
    seed_dirs = sorted(folder.glob("seed=*/metrics.jsonl"))
    if seed_dirs:
        return {folder.name: [r for p in seed_dirs for r in _read_jsonl(p)]}
    raise SystemExit(f"ppo_pendulum: folder '{folder}': no sweep.yaml, metrics.jsonl or seed=*/ inside")


def table(folders: list[Path], threshold: float = THRESHOLD) -> tuple[str, list[dict[str, Any]]]:
    rows = []
    for f in folders:
        for label, rs in groups_of(f).items():
            total = max(int(r["env_steps"]) for r in rs)
            edges, by_seed = binned_seeds(rs, total)
            rows.append({"group": label, **milestones(by_seed, edges, threshold)})
    t = int(threshold)
    lines = [f"| group | seeds | steps | median first >= {t} | holds >= {t} | late >= {t} | "
             f"final >= {t} | final IQM | worst final |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        med = "never" if math.isinf(r["median_first"]) else f"{r['median_first'] / 1000:.0f}k"
        lines.append(f"| {r['group']} | {r['seeds']} | {r['total_steps'] // 1000}k | {med} | "
                     f"{r['holds']}/{r['seeds']} | {r['late']}/{r['seeds']} | {r['final_ok']}/{r['seeds']} | "
                     f"{r['final_iqm']:.1f} | {r['final_min']:.1f} |")
    return "\n".join(lines), rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", type=Path)
    p.add_argument("--threshold", type=float, default=THRESHOLD)
    p.add_argument("--out", type=Path, help="also write the markdown table here (and .json beside it)")
    p.add_argument("--export", type=Path, metavar="DIR",
                   help="also write each group's rows (columns: " + ", ".join(KEEP) + ") to "
                        "DIR/<group>.jsonl.gz, which this script reads back like a folder")
    a = p.parse_args(argv)
    if a.export:
        a.export.mkdir(parents=True, exist_ok=True)
        for f in a.dirs:
            for label, rs in groups_of(f).items():
                lines = "".join(json.dumps({k: r.get(k) for k in KEEP}) + "\n" for r in rs)
                name = label.replace(" ", "_").replace(",", "").replace("=", "-")
                folders.write_bytes(a.export / f"{name}.jsonl.gz", gzip.compress(lines.encode(), mtime=0))
    md, rows = table(a.dirs, a.threshold)
    print(md)
    if a.out:
        folders.write_text(a.out, md + "\n")
        folders.write_text(a.out.with_suffix(".json"), json.dumps(rows, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "ppo_pendulum"))
