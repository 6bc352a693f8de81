"""The termination-remedy search: its sweep specs, its rule (fixed before the runs) and its table.

The search (docs/options.md, "The termination-remedy search") is two built-in sweep specs,
configs/sweeps/collapse_search_hopper.yaml and collapse_search_walker2d.yaml: per task one compiled
program of 8 settings x 8 seeds x 299,008 env steps on MuJoCo's C engine, every grid key traced
(eta x beta_target_duration x beta_floor; docs/algorithm.md, "Collapse remedies"):

    oc-jax sweep collapse_search_hopper --out runs/collapse_search/Hopper-v5
    oc-jax sweep collapse_search_walker2d --out runs/collapse_search/Walker2d-v5
    python -m experiments.studies.collapse_search select runs/collapse_search

Rule (`collapse_rule`), written in the specs' headers before any run:
1. per task and setting, the final IQM over the seeds (a seed's final return: its mean
   5000-step-binned return over the last 10 % of training, `oc_jax.report.stats`), divided by
   the baseline's (`BASELINE`: eta 0.1, no rate prior, no floor: the agent of the committed
   8 x 300k comparison), averaged over the tasks;
2. a setting is *eligible* if its options are distinct (`option_search.keeps_options`: >= 2
   options each on > 10 % of the steps and mean duration > 5 steps over the last 10 % of updates,
   the comparison's "distinct seeds") in >= 75 % of the seeds on every task;
3. the eligible setting with the highest mean normalised IQM wins (ties: more distinct seeds, then
   the baseline); if none is eligible, the setting with the most distinct seeds over the tasks
   wins (ties: the higher normalised IQM), and the table says that no setting met the constraint.

`select` reads the finished sweep folders (a parent folder, or the folders themselves; every
number comes from the cells' metrics.jsonl) and writes OUT/collapse_search.md (the table: per task
final IQM with its 95 % bootstrap CI, distinct seeds, usage of the most used option, mean
duration), OUT/collapse_search.json (every seed's final return and distinct flag) and prints the
choice as the `--set` keys that reproduce it (`--remedy` of experiments/studies/options_vs_ppo.py).
`compare --task T --ppo DIR --agent LABEL=DIR ...` writes the full-size comparison's table for one
task from any sweep folders (one agent per folder; OUT/<task>/result.json and OUT/options_vs_ppo.*
in experiments/studies/options_vs_ppo.py's format: final IQM and mean with 95 % bootstrap CIs,
P(> PPO) with its CI, usage, durations, distinct seeds).
With `select --config-out PATH` it also writes configs/oc_mujoco.yaml with the choice's option keys to
PATH, a new file (the shipped config keeps its name when PATH replaces it; docs/options.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from experiments.studies.option_search import DISTINCT_SHARE, setting_scores
from experiments.studies.options_vs_ppo import option_summary
from oc_jax.report import stats
from oc_jax.report import sweeps as sweep_report
from oc_jax.run import folders

SPECS = ("collapse_search_hopper", "collapse_search_walker2d")  # configs/sweeps/<name>.yaml
BASELINE = {"eta": 0.1, "beta_target_duration": 0.0, "beta_floor": 0.0}


def setting_result(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One setting on one task: `option_search.setting_scores` (final returns, IQM, distinct seeds)
    plus the IQM's 95 % bootstrap CI and the option statistics of the last 10 % of updates."""
    s = setting_scores(rows)
    summary = stats.summarize(np.asarray(s["finals"], float))
    return {**s, "iqm_lo": summary["iqm_lo"], "iqm_hi": summary["iqm_hi"],
            "options": option_summary(rows)}


def collapse_rule(table: dict[str, dict[str, dict[str, Any]]], baseline: str | None,
                  share: float = DISTINCT_SHARE) -> dict[str, Any]:
    """The rule (module docstring) on {setting label: {task: setting_result}}; `baseline` is the
    label of `BASELINE`. Settings missing a task are left out."""
    tasks = sorted({t for v in table.values() for t in v})
    complete = {k: v for k, v in table.items() if all(t in v for t in tasks)}
    norm: dict[str, float] = {}
    for k, v in complete.items():
        ratios = [v[t]["final_iqm"] / complete[baseline][t]["final_iqm"]
                  if baseline in complete and complete[baseline][t]["final_iqm"] else np.nan
                  for t in tasks]
        norm[k] = float(np.mean(ratios))
    distinct = {k: sum(x["keeps"] for x in v.values()) for k, v in complete.items()}
    eligible = [k for k, v in complete.items()
                if all(x["keeps"] >= share * len(x["seeds"]) for x in v.values())]

    def by_iqm(k):  # ties: more distinct seeds, then the baseline (no change without a gain)
        return (-np.nan_to_num(norm[k], nan=-np.inf), -distinct[k], k != baseline)

    def by_distinct(k):
        return (-distinct[k], -np.nan_to_num(norm[k], nan=-np.inf), k != baseline)

    best = (min(eligible, key=by_iqm) if eligible
            else min(complete, key=by_distinct) if complete else None)
    return {"tasks": tasks, "settings": table, "normalised_iqm": norm, "distinct": distinct,
            "baseline": baseline, "eligible": eligible, "best": best,
            "rule_fallback": not eligible, "distinct_share": share}


def sweep_dirs(paths: list[Path]) -> list[Path]:
    """Sweep folders: each path itself if it is one, else its sub-folders that are."""

    marked = lambda d: (d / folders.SWEEP_FILE).is_file()  # noqa: E731
    return [q for d in paths for q in ([d] if marked(d) else sorted(x for x in d.iterdir() if marked(x)))]


def baseline_label(grid: dict[str, list[Any]]) -> str:
    """The setting label (`sweep_spec.setting_label`) of BASELINE in a spec's grid order."""
    from oc_jax.run.sweep_spec import setting_label

    return setting_label({k: BASELINE[k] for k in grid if k in BASELINE})


def select(dirs: list[Path]) -> dict[str, Any]:
    """The rule over finished sweep folders (one per task; a task's env names it)."""
    from oc_jax.run import sweep_folder

    table: dict[str, dict[str, dict[str, Any]]] = {}
    base = None
    for d in dirs:
        spec = sweep_folder.read_spec(d)
        base = baseline_label(spec.grid)
        for label, rows in sweep_report.curves(d).items():
            if rows:
                table.setdefault(label, {})[spec.base["env"]] = setting_result(rows)
    return collapse_rule(table, base)


def overrides(label: str) -> list[str]:
    """A setting label 'k=v, k=v' as KEY=VALUE strings."""
    return [kv.strip() for kv in label.split(",")] if label and label != "base" else []


def write_table(out: Path, sel: dict[str, Any]) -> str:
    """OUT/collapse_search.md and .json; returns the markdown."""
    md = markdown(sel)
    out.mkdir(parents=True, exist_ok=True)
    folders.write_text(out / "collapse_search.md", md)
    folders.write_text(out / "collapse_search.json", json.dumps(sel, indent=1, default=float) + "\n")
    return md


def markdown(sel: dict[str, Any]) -> str:
    """The search's table of `select`'s result: per setting (best first) the normalised IQM and per
    task the final IQM [95 % CI], distinct seeds, top option's usage and mean duration; the choice."""
    head = " | ".join(f"{t}: final IQM [95 % CI] | distinct | top usage | duration" for t in sel["tasks"])
    lines = [f"| setting | IQM / baseline (mean over tasks) | {head} |",
             "|---|---|" + "---|---|---|---|" * len(sel["tasks"])]
    for k in sorted(sel["normalised_iqm"], key=lambda k: (-np.nan_to_num(sel["normalised_iqm"][k],
                                                                           nan=-np.inf), k)):
        cells = []
        for t in sel["tasks"]:
            v = sel["settings"][k][t]
            o = v.get("options") or {}
            usage = (o.get("usage") or [np.nan])[0]
            cells.append(f"{v['final_iqm']:.0f} [{v['iqm_lo']:.0f}, {v['iqm_hi']:.0f}] | "
                         f"{v['keeps']}/{len(v['seeds'])} | {usage:.2f} | {o.get('duration', np.nan):.1f}")
        mark = " **(selected)**" if k == sel["best"] else ""
        mark += " (baseline)" if k == sel["baseline"] else ""
        lines.append(f"| {k}{mark} | {sel['normalised_iqm'][k]:.3f} | " + " | ".join(cells) + " |")
    if sel["rule_fallback"]:
        lines.append(f"\nNo setting had distinct options in >= {sel['distinct_share']:.0%} of the seeds "
                     "on every task; the setting with the most distinct seeds is selected.")
    if sel["best"] is not None:
        lines.append(f"\nSelected: `{' '.join(overrides(sel['best']))}`")
    return "\n".join(lines) + "\n"


OPTION_KEYS = ("option_policy", "option_ent_coef", "deliberation_cost", "diversity_coef", "option_ent_floor",
               "option_ent_floor_coef", "interest", "anneal_eta", "eta", "beta_target_duration",
               "beta_floor", "beta_reg_coef")  # what the search fixes or searches in the option agent
SHIPPED = Path(__file__).resolve().parents[2] / "configs" / "oc_mujoco.yaml"


def chosen_keys(sweep_dir: Path, label: str) -> dict[str, Any]:
    """The option keys (`OPTION_KEYS`) of the selected setting's cells in one search folder."""
    from oc_jax.core.config import to_dict
    from oc_jax.run import sweep_folder
    from oc_jax.run.sweep_spec import cells, setting_label

    cell = next(c for c in cells(sweep_folder.read_spec(sweep_dir)) if setting_label(c.setting) == label)
    d = to_dict(cell.config)
    return {k: d[k] for k in OPTION_KEYS}


def config_change(shipped: Path, keys: dict[str, Any]) -> dict[str, Any]:
    """The keys whose value differs from what `shipped` (a config file) resolves to."""
    from oc_jax.core.config import load, to_dict

    now = to_dict(load(shipped))
    return {k: v for k, v in keys.items() if now[k] != v}


def _yaml_value(v: Any) -> str:
    import yaml

    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


def shipped_config_text(text: str, keys: dict[str, Any], note: str) -> str:
    """`text` (a config YAML's lines) with each top-level `key: value` line of `keys` replaced in
    place (its comment kept), the keys it lacks appended after `note` (a comment line)."""
    lines, seen = text.splitlines(), set()
    for i, line in enumerate(lines):
        k = line.split(":", 1)[0].strip()
        if k in keys and not line.startswith((" ", "#")):
            comment = line[line.index("#"):] if "#" in line else ""
            lines[i] = f"{k}: {_yaml_value(keys[k])}" + (f"  {comment}" if comment else "")
            seen.add(k)
    rest = [k for k in keys if k not in seen]
    if rest:
        lines += [f"# {note}"] + [f"{k}: {_yaml_value(keys[k])}" for k in rest]
    return "\n".join(lines) + "\n"


def folder_rows(d: Path) -> list[dict[str, Any]]:
    """Every finished cell's rows of a sweep folder that holds ONE setting (its seeds); ValueError
    naming the folder when it holds several (compare one agent per folder)."""
    groups = sweep_report.curves(d)
    if len(groups) > 1:
        raise ValueError(f"'{d}' holds {len(groups)} settings ({', '.join(groups)}); one agent per folder")
    return [r for rows in groups.values() for r in rows]


def results(ppo: Path, agents: dict[str, Path]) -> dict[str, Any]:
    """{"total_steps", "agents": {"PPO" and each of `agents`: options_vs_ppo's per-agent result}}
    of sweep folders holding one agent each (ValueError naming an agent with no finished cell)."""
    from experiments.studies import options_vs_ppo as ovp

    rows = {"PPO": folder_rows(ppo), **{k: folder_rows(v) for k, v in agents.items()}}
    empty = [k for k, v in rows.items() if not v]
    if empty:
        raise ValueError(f"agent '{empty[0]}': no finished cell")
    total = max(int(r["env_steps"]) for v in rows.values() for r in v)
    res = {"total_steps": total, "agents": {"PPO": ovp.agent_result(rows["PPO"], total, None)}}
    ppo_final = np.array(res["agents"]["PPO"]["final"])
    for k in agents:
        res["agents"][k] = ovp.agent_result(rows[k], total, ppo_final)
    return res


def compare(task: str, ppo: Path, agents: dict[str, Path], out: Path) -> dict[str, Any]:
    """The comparison's table for one task from any sweep folders (one agent each): writes
    OUT/<task>/result.json in experiments/studies/options_vs_ppo.py's format (every seed's final
    return, final IQM and mean with 95 % bootstrap CIs, P(> PPO) with its CI, option usage,
    durations, distinct seeds) and redraws OUT/options_vs_ppo.{md,json,png} over every task there."""
    from experiments.studies import options_vs_ppo as ovp

    res = results(ppo, agents)
    (out / task).mkdir(parents=True, exist_ok=True)
    folders.write_text(out / task / "result.json", json.dumps(res, indent=1) + "\n")
    ovp.report(out)
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("select", help="apply the rule to finished sweep folders and write the table")
    s.add_argument("dirs", nargs="+", type=Path, help="the search folder, or its sweep folders")
    s.add_argument("--out", type=Path, help="where the table goes (default: the search folder)")
    s.add_argument("--config-out", type=Path, metavar="PATH",
                   help="also write configs/oc_mujoco.yaml with the selected setting's option keys to "
                        "PATH (a new file; the shipped config itself is never touched)")
    c = sub.add_parser("compare", help="the comparison's table for one task from any sweep folders")
    c.add_argument("--task", required=True, help="the task's name in the table (one of "
                   "experiments/studies/options_vs_ppo.py's TASKS: walker2d, hopper, halfcheetah, ant, "
                   "inverted_pendulum)")
    c.add_argument("--ppo", type=Path, required=True, help="PPO's sweep folder")
    c.add_argument("--agent", action="append", required=True, metavar="LABEL=DIR",
                   help="an option agent's sweep folder (repeat for more)")
    c.add_argument("--out", type=Path, required=True, help="OUT/<task>/result.json, OUT/options_vs_ppo.*")
    a = p.parse_args(argv)
    if a.cmd == "compare":
        from experiments.studies.options_vs_ppo import TASKS
        from oc_jax.run.folders import SWEEP_FILE

        agents = dict(x.split("=", 1) for x in a.agent if "=" in x)
        bad = ([f"--task: must be one of {', '.join(TASKS)} (got {a.task!r})"] if a.task not in TASKS else [])
        bad += [f"--agent: must be LABEL=DIR (got {x!r})" for x in a.agent if "=" not in x]
        bad += [f"--agent {k}: '{v}' is not a sweep folder" for k, v in agents.items()
                if not (Path(v) / SWEEP_FILE).is_file()]
        bad += [f"--ppo: '{a.ppo}' is not a sweep folder"] if not (a.ppo / SWEEP_FILE).is_file() else []
        if bad:
            print(f"collapse_search: {bad[0]}", file=sys.stderr)
            return 2
        try:
            compare(a.task, a.ppo, {k: Path(v) for k, v in agents.items()}, a.out)
        except ValueError as e:
            print(f"collapse_search: {e}", file=sys.stderr)
            return 2
        print((a.out / "options_vs_ppo.md").read_text())
        return 0
    if a.config_out is not None and a.config_out.exists():
        print(f"collapse_search: --config-out: '{a.config_out}' exists (a new file only)", file=sys.stderr)
        return 2
    missing = [d for d in a.dirs if not d.is_dir()]
    if missing:
        print(f"collapse_search: dirs: '{missing[0]}' is not a folder", file=sys.stderr)
        return 2
    dirs = sweep_dirs(a.dirs)
    if not dirs:
        print(f"collapse_search: dirs: no sweep folder in {' '.join(map(str, a.dirs))}", file=sys.stderr)
        return 2
    out = a.out or (a.dirs[0] if len(a.dirs) == 1 and dirs != a.dirs else dirs[0].parent)
    sel = select(dirs)
    print(write_table(out, sel))
    if a.config_out is not None and sel["best"] is not None:
        change = config_change(SHIPPED, chosen_keys(dirs[0], sel["best"]))
        folders.rewrite_tracked(a.config_out, shipped_config_text(
            SHIPPED.read_text(), change, "the termination-remedy search's pick (docs/options.md)"))
        print(f"collapse_search: {a.config_out}: oc_mujoco with "
              f"{' '.join(f'{k}={v}' for k, v in change.items()) or 'no change'}")
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "collapse_search"))
