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

    python -m experiments.studies.option_search run --tasks inverted_pendulum --steps 100000 \
        --seeds 3 --out DIR
    python -m experiments.studies.option_search select DIR        # writes DIR/search.md and DIR/search.json

Validation on fresh seeds is a separate `oc-jax train` / sweep with `--set seed=100` (docs/options.md).

The remedy search (`run --search remedies`, `select --search remedies`; docs/options.md, "The
remedy search"): per task, the collapse remedies on top of configs/oc_mujoco.yaml with the
diagnostics on, in two programs (interest functions are a static switch):

    softmax:   diversity_coef x option_ent_floor  (DEOC reward; entropy floor on pi_Omega)
    interest:  interest functions on, nothing else changed

Its rule, fixed before its runs: per task, each setting's final IQM over seeds (final = mean
5000-step-binned return over the last 10 %), divided by the IQM of the unchanged setting (the first
cell: diversity 0, floor 0, no interest); a setting is *eligible* if its options are distinct
(`keeps_options`) in >= 3/4 of the seeds on every task; the eligible setting with the highest mean
normalised IQM over tasks wins (ties: more distinct seeds, then the baseline). If none is eligible, the best
normalised IQM is reported with its distinct counts and the rule says that no setting met the
constraint.

The diagnosis (`diagnose DIR ...`; docs/options.md, "Why the options collapse"): per sweep folder and
setting (or per `--by` group), the diag/* metrics with each seed's options ranked by their share of
the samples (rank 0 = the most used; `report.plots.ranked_diagnostics`), averaged over seeds, early
(first 20 % of updates) and late (last 20 %), written to OUT.md / OUT.json, and one
option_diagnostics figure per group (OUT_<group>.png, `report.plots.plot_diagnostics`).

    python -m experiments.studies.option_search diagnose runs/remedies/*/ --out DIR/diagnosis
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from oc_jax.report import stats
from oc_jax.report import sweeps as sweep_report
from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]

GRIDS: dict[str, dict[str, list[Any]]] = {
    "epsilon_greedy": {"deliberation_cost": [0.0, 0.01, 0.1], "eta": [0.01, 0.1]},
    "softmax": {"deliberation_cost": [0.0, 0.01, 0.1], "eta": [0.01, 0.1],
                "option_ent_coef": [0.01, 0.1]},
}
REMEDY_GRIDS: dict[str, tuple[dict[str, Any], dict[str, list[Any]]]] = {  # family -> (set, grid)
    "softmax": ({}, {"diversity_coef": [0.0, 0.05], "option_ent_floor": [0.0, 0.4]}),
    "interest": ({"interest": True}, {"diversity_coef": [0.0]}),
}
DISTINCT_SHARE = 0.75  # the remedy search's constraint: distinct options in >= 3/4 of the seeds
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
            "keeps": int(sum(keep)), "keeps_all": all(keep),
            "final_iqm": float(stats.iqm(np.asarray(final, float))),
            "finals": [float(x) for x in final], "distinct": [bool(k) for k in keep]}


def select_remedies(dirs: list[Path]) -> dict[str, Any]:
    """The remedy search's rule (module docstring) over its sweep folders (task x family)."""
    from oc_jax.run import sweep_folder

    table: dict[str, dict[str, dict[str, Any]]] = {}
    for d in dirs:
        spec = sweep_folder.read_spec(d)
        task = spec.base["env"]
        fam = "interest" if spec.base.get("interest") else "softmax"
        for label, rows in sweep_report.curves(d).items():
            key = "interest" if fam == "interest" else label
            table.setdefault(key, {})[task] = setting_scores(rows)
    return remedy_rule(table)


def remedy_rule(table: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """The rule on {setting label: {task: setting_scores}}; the baseline is the label whose grid
    values are all 0 (not "interest")."""
    tasks = sorted({t for v in table.values() for t in v})
    complete = {k: v for k, v in table.items() if all(t in v for t in tasks)}
    base_key = next((k for k in complete if k != "interest"
                     and all(float(x.split("=")[1]) == 0.0 for x in k.split(", "))), None)
    norm: dict[str, float] = {}
    for k, v in complete.items():
        ratios = [v[t]["final_iqm"] / complete[base_key][t]["final_iqm"] if base_key else np.nan
                  for t in tasks]
        norm[k] = float(np.mean(ratios))
    eligible = [k for k, v in complete.items()
                if all(x["keeps"] >= DISTINCT_SHARE * len(x["seeds"]) for x in v.values())]
    pool = eligible or list(complete)

    def key(k):  # exact ties: more distinct seeds, then the baseline (no change without a gain)
        return (-norm[k], -sum(x["keeps"] for x in complete[k].values()), k != base_key)

    best = min(pool, key=key) if pool else None
    return {"tasks": tasks, "settings": table, "normalised_iqm": norm, "baseline": base_key,
            "eligible": eligible, "best": best, "rule_fallback": not eligible}


def write_remedy_selection(out: Path, sel: dict[str, Any]) -> str:
    head = " | ".join(f"{t}: final IQM / distinct seeds" for t in sel["tasks"])
    lines = [f"| setting | IQM / baseline (mean over tasks) | {head} |",
             "|---|---|" + "---|" * len(sel["tasks"])]
    for k in sorted(sel["normalised_iqm"], key=lambda k: -sel["normalised_iqm"][k]):
        cells = [f"{v['final_iqm']:.0f} / {v['keeps']}/{len(v['seeds'])}"
                 for v in (sel["settings"][k][t] for t in sel["tasks"])]
        mark = " **(selected)**" if k == sel["best"] else ""
        mark += " (baseline)" if k == sel["baseline"] else ""
        lines.append(f"| {k}{mark} | {sel['normalised_iqm'][k]:.3f} | " + " | ".join(cells) + " |")
    if sel["rule_fallback"]:
        lines.append(f"\nNo setting had distinct options in >= {DISTINCT_SHARE:.0%} of the seeds on "
                     "every task; the best normalised IQM is marked.")
    md = "\n".join(lines) + "\n"
    folders.write_text(out / "remedies.md", md)
    folders.write_text(out / "remedies.json", json.dumps(sel, indent=1, default=float) + "\n")
    return md


def select(dirs: list[Path]) -> dict[str, Any]:
    """Apply the rule over sweep folders (each folder: one task x one policy over options)."""
    from oc_jax.run import sweep_folder

    table: dict[str, dict[str, dict[str, Any]]] = {}  # setting -> task -> scores
    for d in dirs:
        spec = sweep_folder.read_spec(d)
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
    folders.write_text(out / "search.md", md)
    folders.write_text(out / "search.json", json.dumps(sel, indent=1, default=float) + "\n")
    return md


# ------------------------------------------------------------------------------------------------
# the diagnosis


def _phase_mean(v: np.ndarray, phase: str, frac: float = 0.2) -> np.ndarray:
    """Mean over seeds and over the first / last `frac` of the updates of v [seeds, U, ...]."""
    u = v.shape[1]
    n = max(1, int(round(frac * u)))
    part = v[:, :n] if phase == "early" else v[:, u - n:]
    with np.errstate(all="ignore"):
        return np.nanmean(part.reshape(-1, *part.shape[2:]), axis=0)


def diagnosis(rows: list[dict[str, Any]], num_options: int = 2) -> dict[str, Any]:
    """The collapse diagnostics of one group of seeds: ranked diag/* (rank 0 = most used option),
    early and late means over seeds; plus the policy over options' entropy, option duration and the
    distinct-seed count of the remedy rule (`keeps_options`)."""
    from oc_jax.report.plots import ranked_diagnostics

    d = ranked_diagnostics(rows, num_options)
    seeds = sorted({r["seed"] for r in rows})
    out: dict[str, Any] = {"seeds": len(seeds),
                           "distinct": int(sum(keeps_options([r for r in rows if r["seed"] == s])
                                               for s in seeds))}
    for phase in ("early", "late"):
        ph: dict[str, Any] = {}
        for k, v in d.items():
            if k.startswith("diag/"):
                ph[k[5:]] = np.asarray(_phase_mean(v, phase)).tolist()
        for k in ("option_duration", "loss/option_entropy", "episode_return"):
            vals = np.array([[np.nan if r.get(k) is None else r[k] for r in
                              sorted((x for x in rows if x["seed"] == s), key=lambda x: x["env_steps"])]
                             for s in seeds], float) if k in rows[0] else None
            if vals is not None:
                ph[k.split("/")[-1]] = float(_phase_mean(vals, phase))
        out[phase] = ph
    return out


def _f(v: Any, digits: int = 2) -> str:
    return "–" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def write_diagnosis(groups: dict[str, dict[str, Any]], out: Path) -> str:
    """OUT.md (one row per group and phase) and OUT.json."""
    lines = ["| group | phase | sample share (rank 0 / 1) | mean abs A (0 / 1) | "
             "Q(s',w) - V(s') + eta (0 / 1) | beta (0 / 1) | rank-0 usage by V tercile (low / mid / "
             "high) | duration | pi_Omega entropy | non-greedy re-choices | Q gap | return |",
             "|" + "---|" * 12]
    for g, dg in groups.items():
        for phase in ("early", "late"):
            p = dg[phase]
            pair = lambda k: " / ".join(_f(x) for x in p.get(k, [])) or "–"  # noqa: E731
            beta = [float(np.mean(b)) for b in p.get("beta_by_region", [])]
            reg = " / ".join(_f(x) for x in (p.get("usage_by_region") or [[]])[0]) or "–"
            lines.append(
                f"| {g} ({dg['distinct']}/{dg['seeds']} distinct) | {phase} | "
                f"{pair('sample_share_by_option')} | {pair('adv_abs_by_option')} | "
                f"{pair('term_adv_by_option')} | {' / '.join(_f(b) for b in beta)} | {reg} | "
                f"{_f(p.get('option_duration'), 1)} | {_f(p.get('option_entropy'))} | "
                f"{_f(p.get('nongreedy_rate'))} | {_f(p.get('q_gap'), 3)} | "
                f"{_f(p.get('episode_return'), 0)} |")
    md = "\n".join(lines) + "\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    folders.write_text(out.with_suffix(".md"), md)
    folders.write_text(out.with_suffix(".json"), json.dumps(groups, indent=1, default=float) + "\n")
    return md


def unique_names(dirs: list[Path]) -> list[str]:
    """Each folder's shortest path suffix (last 1, 2, ... parts) that no other folder of `dirs`
    shares: `a/hopper/remedy`, `a/walker2d/remedy` -> `hopper/remedy`, `walker2d/remedy`."""
    parts = [Path(os.path.abspath(d)).parts for d in dirs]  # links keep the name they were given
    names = []
    for mine in parts:
        for k in range(1, len(mine) + 1):
            if all(other[-k:] != mine[-k:] for other in parts if other != mine):
                break
        names.append("/".join(mine[-k:]))
    return names


def diagnose(dirs: list[Path], out: Path, by: list[str] | None = None) -> str:
    """`diagnosis` of every setting (or `by` group) of each sweep folder, with one figure each."""
    from oc_jax.report.plots import plot_diagnostics
    from oc_jax.run import sweep_folder

    groups: dict[str, dict[str, Any]] = {}
    out.parent.mkdir(parents=True, exist_ok=True)
    for d, dname in zip(dirs, unique_names(dirs)):  # two `remedy` folders of two tasks stay apart
        spec = sweep_folder.read_spec(d)
        for label, rows in sweep_report.curves(d, by=by).items():
            rows = [r for r in rows if "diag/sample_share_by_option" in r]
            if not rows:
                continue
            n = int(spec.base.get("num_options", 2))
            name = f"{dname}: {label}" if label else dname
            groups[name] = diagnosis(rows, n)
            fig = out.parent / f"{out.name}_{re.sub(r'[^A-Za-z0-9.-]+', '_', name).strip('_')}.png"
            plot_diagnostics(rows, n, fig, name)
            groups[name]["figure"] = fig.name
    return write_diagnosis(groups, out)


def run(tasks: list[str], out: Path, steps: int, seeds: int, options: int,
        policies: list[str], extra: dict[str, Any], search: str = "policy") -> int:
    from oc_jax.run import sweep as sw
    from oc_jax.run import sweep_folder, sweep_spec

    families = ({p: ({"option_policy": p}, GRIDS[p]) for p in policies} if search == "policy"
                else REMEDY_GRIDS)
    diag = {} if search == "policy" else {"diagnostics": True}
    for t in tasks:
        for fam, (sets, grid) in families.items():
            d = out / f"{t}-{fam}"
            if not (d / folders.SWEEP_FILE).is_file():
                spec = sweep_spec.make_spec(config=str(BASE), overrides={"env": t, "total_steps": steps,
                                                                         "num_options": options, **diag,
                                                                         **sets, **extra},
                                    seeds=seeds, grid=grid)
                d.mkdir(parents=True, exist_ok=True)
                sweep_folder.write_spec(spec, d)
            s = sw.run_sweep(None, d, resume=True, progress=False)
            if s["interrupted"] is not None:
                return 128 + s["interrupted"]
    dirs = sorted(p for p in out.iterdir() if (p / folders.SWEEP_FILE).is_file())
    print(write_selection(out, select(dirs)) if search == "policy"
          else write_remedy_selection(out, select_remedies(dirs)))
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
    r.add_argument("--search", choices=("policy", "remedies"), default="policy")
    s = sub.add_parser("select")
    s.add_argument("dirs", nargs="+", type=Path, help="search folder, or its sweep folders")
    s.add_argument("--search", choices=("policy", "remedies"), default="policy")
    g = sub.add_parser("diagnose", help="the collapse diagnostics (diag/*) of sweep folders")
    g.add_argument("dirs", nargs="+", type=Path, help="sweep folders")
    g.add_argument("--out", type=Path, required=True, help="OUT.md, OUT.json, OUT_<group>.png")
    g.add_argument("--by", nargs="+", help="group the cells by these keys (default: the setting)")
    a = p.parse_args(argv)
    try:
        return _command(a)
    except folders.RunDirError as e:  # an output file that is not oc-jax's (nothing written)
        print(f"option_search: error: {e}", file=sys.stderr)
        return 2


def _command(a: argparse.Namespace) -> int:
    if a.cmd == "diagnose":
        folders.check_outputs([a.out.with_suffix(".md"), a.out.with_suffix(".json")])
        print(diagnose(a.dirs, a.out, a.by))
        return 0
    if a.cmd == "select":

        dirs = [q for d in a.dirs for q in ([d] if (d / folders.SWEEP_FILE).is_file()
                                             else sorted(x for x in d.iterdir()
                                                         if (x / folders.SWEEP_FILE).is_file()))]
        if not dirs:
            raise folders.RunDirError(f"select: {', '.join(map(str, a.dirs))}: no sweep folder (with "
                                      f"{folders.SWEEP_FILE}) there: nothing to select from, "
                                      "nothing written")
        lone = len(a.dirs) == 1 and not (a.dirs[0] / folders.SWEEP_FILE).is_file()
        out = a.dirs[0] if lone else dirs[0]
        folders.check_outputs([out / f"{'search' if a.search == 'policy' else 'remedies'}.{x}"
                               for x in ("md", "json")])
        print(write_selection(out, select(dirs)) if a.search == "policy"
              else write_remedy_selection(out, select_remedies(dirs)))
        return 0
    from oc_jax.core.config import parse_overrides

    return run(a.tasks, a.out, a.steps, a.seeds, a.options, a.policies, parse_overrides(a.set),
               a.search)


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "option_search"))
