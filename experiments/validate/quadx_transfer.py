"""Transfer between the QuadX-Waypoints twin and PyFlyt: evaluate trained runs in both envs.

For each run folder, `oc-jax eval`'s own path (`report.evaluate.run_eval`, with `env=` for the
switch) plays N episodes in the env it was trained on and in the other one; per episode we report the
return and the waypoints reached (steps whose reward is >= 50: a reach sets the step's reward to
+100, every other step's reward is below 10). Rows are written to --out as soon as measured.

    python -m experiments.validate.quadx_transfer \\
        --runs experiments/results/quadx_waypoints_ppo RUN_ON_TWIN --episodes 100 \\
        --out experiments/results/quadx_transfer/quadx_transfer.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]

TWIN, PYFLYT = "quadx_waypoints", "pyflyt:QuadX-Waypoints-v4"
REACH_REWARD = 50.0


def waypoints_per_episode(eval_dir: Path) -> np.ndarray:
    from oc_jax.report.eval_files import read_trace

    t = read_trace(eval_dir)
    ep = t["episode"].astype(int)
    return np.bincount(ep, weights=(t["reward"] >= REACH_REWARD).astype(float), minlength=ep.max() + 1)


def _ci(x) -> dict:
    x = np.asarray(x, np.float64)
    half = 1.96 * x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else float("nan")
    return {"mean": round(float(x.mean()), 2), "ci95": [round(float(x.mean() - half), 2),
                                                         round(float(x.mean() + half), 2)]}


def evaluate_in(run: str, env: str, episodes: int, deterministic: bool, agent: int | None = None) -> dict:
    from oc_jax.report.evaluate import run_eval

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.time()
        s = run_eval(run, episodes, deterministic, seed=0, agent_seed=agent, out=Path(tmp) / "eval",
                     env=env)
        wp = waypoints_per_episode(Path(tmp) / "eval")
    return {"run": run, "trained_env": s["trained_env"], "eval_env": env, "agent_seed": s["agent_seed"],
            "deterministic": deterministic, "episodes": episodes, "return": _ci(s["returns"]),
            "waypoints": _ci(wp), "all_4_reached": round(float((wp >= 4).mean()), 3),
            "length": _ci(s["lengths"]), "seconds": round(time.time() - t0, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", required=True)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--deterministic", action="store_true")
    ap.add_argument("--agent", type=int, default=None, help="training seed of each run (default first)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    rows: list[dict] = []
    for run in args.runs:
        for env in (TWIN, PYFLYT):
            row = evaluate_in(run, env, args.episodes, args.deterministic, args.agent)
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.out:
                folders.write_text(Path(args.out), json.dumps({"rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "quadx_transfer"))
