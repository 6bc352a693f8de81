"""The option-agent search behind configs/oc_mujoco.yaml: a fixed grid, a fixed rule, fresh seeds.

Search (`run`): per task, one sweep per policy over options (a static switch, so one compiled
program each); every other searched key is traced, so each program vmaps all its settings x seeds:

    epsilon_greedy:  deliberation_cost x eta                     (epsilon 0.15)
    softmax:         deliberation_cost x eta x option_ent_coef

on top of configs/oc_mujoco.yaml (PPO's machinery: GAE, normalisers, value clip, global clip,
annealing), with `--options` options (default 2).

Selection (`select`), decided before the search ran:
1. per setting, each seed's final return (mean 5000-step-binned return over the last 10 %) and
   area under the curve (AUC: mean binned return over the whole run, which ranks speed on tasks
   that saturate, such as InvertedPendulum at 1000);
2. a setting *keeps its options* if in every seed >= 2 options each take > 10 % of the steps and
   the mean option duration is > 5 steps over the last 10 % of updates;
3. among settings that keep their options, the best mean rank over tasks of the seeds' mean AUC
   wins; a tie goes to the higher mean final return. If no setting keeps its options, the
   best-ranked setting is reported with its collapse, and the rule says so.

    python experiments/option_search.py run --tasks inverted_pendulum --steps 100000 --seeds 3 --out DIR
    python experiments/option_search.py select DIR        # writes DIR/search.md and DIR/search.json

Validation on fresh seeds is a separate `oc-jax train` / sweep with `--set seed=100` (docs/options.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from oc_jax.report import stats  # noqa: E402
from oc_jax.report import sweeps as sweep_report  # noqa: E402

GRIDS: dict[str, dict[str, list[Any]]] = {
    "epsilon_greedy": {"deliberation_cost": [0.0, 0.01, 0.1], "eta": [0.01, 0.1]},
    "softmax": {"deliberation_cost": [0.0, 0.01, 0.1], "eta": [0.01, 0.1],
                "option_ent_coef": [0.01, 0.1]},
}
BASE = ROOT / "configs" / "oc_mujoco.yaml"
USAGE_MIN, DURATION_MIN = 0.10, 5.0


def keeps_options(rows: list[dict[str, Any]], fraction: float = 0.1) -> bool:
    """One seed's rows: >= 2 options on > 10 % of the steps and mean duration > 5 (last 10 %)."""
    rs = sorted(rows, key=lambda r: r["env_steps"])
    tail = rs[-max(1, int(round(fraction * len(rs)))):]
    u = np.nanmean(np.array([[np.nan if v is None else v for v in r["option_usage"]] for r in tail],
                            float), axis=0)
    d = np.array([np.nan if r.get("option_duration") is None else r["option_duration"] for r in tail],
                 float)
    return bool(np.sum(u > USAGE_MIN) >= 2 and np.isfinite(d).any() and np.nanmean(d) > DURATION_MIN)


def setting_scores(rows: list[dict[str, Any]]) -> dict[str, Any]:
    total = max(int(r["env_steps"]) for r in rows)
    _, by_seed = stats.binned_seeds(rows, total)
    seeds = sorted(by_seed)
    curves = np.stack([by_seed[s] for s in seeds])
    final = stats.final_returns(curves)
    auc = np.nanmean(curves, axis=1)
    keep = [keeps_options([r for r in rows if r["seed"] == s]) for s in seeds]
    return {"seeds": seeds, "final": float(np.mean(final)), "auc": float(np.mean(auc)),
            "keeps": int(sum(keep)), "keeps_all": all(keep)}


def select(dirs: list[Path]) -> dict[str, Any]:
    """Apply the rule over sweep folders (each folder: one task x one policy over options)."""
    from oc_jax.run import sweep as sw

    table: dict[str, dict[str, dict[str, Any]]] = {}  # setting -> task -> scores
    for d in dirs:
        spec = sw.read_spec(d)
        task, policy = spec.base["env"], spec.base["option_policy"]
        for label, rows in sweep_report.curves(d).items():
            table.setdefault(f"option_policy={policy}, {label}", {})[task] = setting_scores(rows)
    tasks = sorted({t for v in table.values() for t in v})
    complete = {k: v for k, v in table.items() if all(t in v for t in tasks)}
    ranks = {k: 0.0 for k in complete}
    for t in tasks:
        order = sorted(complete, key=lambda k: -complete[k][t]["auc"])
        for i, k in enumerate(order):
            ranks[k] += (i + 1) / len(tasks)
    keeping = [k for k in complete if all(v["keeps_all"] for v in complete[k].values())]
    pool = keeping or list(complete)

    def key(k):
        return (ranks[k], -np.mean([complete[k][t]["final"] for t in tasks]))

    best = min(pool, key=key) if pool else None
    return {"tasks": tasks, "settings": table, "rank": ranks, "keeping": keeping, "best": best,
            "rule_fallback": not keeping}


def write_selection(out: Path, sel: dict[str, Any]) -> str:
    lines = ["| setting | mean rank | " + " | ".join(f"{t}: AUC / final / seeds keeping options"
                                                  for t in sel["tasks"]) + " |",
             "|---|---|" + "---|" * len(sel["tasks"])]
    for k in sorted(sel["rank"], key=lambda k: sel["rank"][k]):
        cells = [f"{v['auc']:.0f} / {v['final']:.0f} / {v['keeps']}/{len(v['seeds'])}"
                 for v in (sel["settings"][k][t] for t in sel["tasks"])]
        mark = " **(selected)**" if k == sel["best"] else ""
        lines.append(f"| {k}{mark} | {sel['rank'][k]:.2f} | " + " | ".join(cells) + " |")
    if sel["rule_fallback"]:
        lines.append("\nNo setting kept its options in every seed; the best-ranked one is shown.")
    md = "\n".join(lines) + "\n"
    (out / "search.md").write_text(md)
    (out / "search.json").write_text(json.dumps(sel, indent=1, default=float) + "\n")
    return md


def run(tasks: list[str], out: Path, steps: int, seeds: int, options: int,
        policies: list[str], extra: dict[str, Any]) -> int:
    from oc_jax.run import sweep as sw

    for t in tasks:
        for pol in policies:
            d = out / f"{t}-{pol}"
            if not (d / sw.SWEEP_FILE).is_file():
                spec = sw.make_spec(config=str(BASE), overrides={"env": t, "total_steps": steps,
                                                                 "num_options": options,
                                                                 "option_policy": pol, **extra},
                                    seeds=seeds, grid=GRIDS[pol])
                d.mkdir(parents=True, exist_ok=True)
                sw.write_spec(spec, d)
            s = sw.run_sweep(None, d, resume=True, progress=False)
            if s["interrupted"] is not None:
                return 128 + s["interrupted"]
    print(write_selection(out, select(sorted(p for p in out.iterdir() if (p / sw.SWEEP_FILE).is_file()))))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--tasks", nargs="+", default=["inverted_pendulum"])
    r.add_argument("--steps", type=int, default=100_000)
    r.add_argument("--seeds", type=int, default=3)
    r.add_argument("--options", type=int, default=2)
    r.add_argument("--policies", nargs="+", default=list(GRIDS), choices=list(GRIDS))
    r.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend")
    s = sub.add_parser("select")
    s.add_argument("dirs", nargs="+", type=Path, help="search folder, or its sweep folders")
    a = p.parse_args(argv)
    if a.cmd == "select":
        from oc_jax.run import sweep as sw

        dirs = [q for d in a.dirs for q in ([d] if (d / sw.SWEEP_FILE).is_file()
                                             else sorted(x for x in d.iterdir()
                                                         if (x / sw.SWEEP_FILE).is_file()))]
        out = a.dirs[0] if len(a.dirs) == 1 and not (a.dirs[0] / sw.SWEEP_FILE).is_file() else dirs[0]
        print(write_selection(out, select(dirs)))
        return 0
    from oc_jax.core.config import parse_overrides

    return run(a.tasks, a.out, a.steps, a.seeds, a.options, a.policies, parse_overrides(a.set))


if __name__ == "__main__":
    sys.exit(main())
