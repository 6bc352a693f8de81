"""Transfer between the engines: train on one engine, evaluate on the others, 100 episodes each.

For each task (default InvertedPendulum-v5 and Walker2d-v5, short runs for a CPU) one agent is
trained with `oc-jax train --config <task config> --set physics=native` and one with
`physics=mjx`; each is then evaluated (stochastic policy, as trained; `--episodes` episodes in
parallel, one per env, each to its end or the 1000-step limit) on

* the native engine (MuJoCo C through the callback),
* the MJX engine,
* gymnasium on the host (`gym:<id>` through oc_jax/envs/host_pool.py, episodes one after another),

and the mean return (with its standard error) and mean episode length go to one JSON file and a
markdown table.

    python -m experiments.validate.engines_transfer --out experiments/results/engines/transfer_cpu
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]
# the built-in configs trained: the default run (2 options, lr 3e-4, horizon 2048: InvertedPendulum-v5
# reaches 1000 in 150k steps) and the paper setting on Walker2d-v5
CONFIGS = {"InvertedPendulum-v5": "default", "Walker2d-v5": "walker2d"}


def evaluate_on(run_dir: Path, episodes: int, seed: int, limit: int | None = None) -> dict:
    """The run's agent on the native engine, MJX and gymnasium; `limit`: evaluate episodes to
    their end or `limit` steps instead of the trained episode length (each row then counts the
    episodes that reached it)."""
    from oc_jax.envs import make_env
    from oc_jax.report.agent import load_agent, with_env
    from oc_jax.report.evaluate import evaluate, evaluate_host

    agent = load_agent(run_dir)
    if limit is not None:
        agent = agent._replace(config=agent.config.replace(episode_length=limit))
    cfg = agent.config
    out, secs = {}, {}
    for physics in ("native", "mjx"):
        t0 = time.perf_counter()
        a = agent._replace(config=cfg.replace(physics=physics),
                           env=make_env(cfg.env, cfg.episode_length, cfg.reset_pool, physics))
        out[physics] = evaluate(a, episodes, seed=seed)
        secs[physics] = time.perf_counter() - t0
    t0 = time.perf_counter()
    out["gymnasium"] = evaluate_host(with_env(agent, f"gym:{cfg.env}"), episodes, seed=seed)
    secs["gymnasium"] = time.perf_counter() - t0
    rows = {}
    for k, tr in out.items():
        ret, ln = np.asarray(tr.episode_return, float), np.asarray(tr.episode_length, float)
        rows[k] = {"return_mean": float(ret.mean()), "return_se": float(ret.std() / np.sqrt(len(ret))),
                   "length_mean": float(ln.mean()), "episodes": int(len(ret)),
                   "eval_seconds": round(secs[k], 1), "episode_limit": cfg.episode_length,
                   "episodes_at_limit": int((ln >= cfg.episode_length).sum())}
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "experiments/results/engines/transfer_cpu")
    ap.add_argument("--tasks", nargs="+", default=list(CONFIGS))
    ap.add_argument("--steps", nargs="+", type=int, default=[150_000, 30_000],
                    help="training steps per task (in --tasks order)")
    ap.add_argument("--runs", type=Path, default=Path("/tmp/oc_jax_transfer_runs"),
                    help="where the training run folders go (not committed)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-limits", nargs="+", type=int,
                    help="evaluation episode limit per task (in --tasks order; default: as trained, 1000)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    result_file = a.out / "transfer.json"
    result = json.loads(result_file.read_text()) if result_file.is_file() else {}
    limits = a.eval_limits or [None] * len(a.tasks)
    for task, steps, limit in zip(a.tasks, a.steps, limits):
        for trained in ("native", "mjx"):
            run = a.runs / f"{task}_{trained}"
            if not (run / "summary.json").is_file():
                subprocess.run([sys.executable, "-m", "oc_jax", "train", "--config", CONFIGS[task],
                                "--set", f"physics={trained}", f"total_steps={steps}",
                                "checkpoint_every=0", "--out", str(run), "--no-progress",
                                "--overwrite"], cwd=ROOT, check=True)
            summary = json.loads((run / "summary.json").read_text())
            result[f"{task} trained on {trained}"] = {
                "task": task, "trained_on": trained, "train_steps": summary["env_steps_per_seed"],
                "train_final_return": summary["final_return"], "eval": evaluate_on(run, a.episodes, a.seed,
                                                                                   limit)}
            folders.write_text(result_file, json.dumps(result, indent=1) + "\n")
            print(json.dumps(result[f"{task} trained on {trained}"]), flush=True)
    lines = ["| task | trained on | steps | eval: native | eval: mjx | eval: gymnasium (host) |",
             "|---|---|---|---|---|---|"]
    for r in result.values():
        if "eval" not in r:  # the "run" entry: command, hardware, what was not run
            continue
        cells = [f"{r['eval'][k]['return_mean']:.1f} ± {r['eval'][k]['return_se']:.1f} "
                 f"(len {r['eval'][k]['length_mean']:.0f})" for k in ("native", "mjx", "gymnasium")]
        lines.append(f"| {r['task']} | {r['trained_on']} | {r['train_steps']} | " + " | ".join(cells) + " |")
    folders.write_text(a.out / "transfer.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "engines_transfer"))
