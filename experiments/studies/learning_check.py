"""A short learning check on one env: train a built-in config for a small budget and keep its curve.

    python -m experiments.studies.learning_check --config ppo_hopper --steps 100000 --seeds 2 \\
        --out experiments/results/learning_check_hopper

Trains with `oc_jax.run.runner.run` into OUT/run (checkpoints stay there, untracked), then copies
the curve (reward_curve.png), metrics.jsonl, config.yaml and summary.json to OUT and writes
OUT/result.json: the first and last logged episode returns per seed and the steps/s, so a cut-off
run leaves nothing half-written in OUT itself. Exit 0 when every seed's last return exceeds its
first (the check learned), 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

from oc_jax.core import config as cfg
from oc_jax.envs.registry import check_config
from oc_jax.report.plots import plot_curve
from oc_jax.run import folders
from oc_jax.run.metrics import read_metrics
from oc_jax.run.runner import run


def first_last(rows: list[dict], seed: int) -> tuple[float, float] | None:
    """(first, last) logged finite episode return of `seed` (None when it finished no episode)."""
    vals = [r["episode_return"] for r in rows if r["seed"] == seed and r.get("episode_return") is not None]
    return (vals[0], vals[-1]) if vals else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="ppo_hopper", help="config file or built-in name (ppo_hopper)")
    p.add_argument("--steps", type=int, default=100_000, help="total_steps per seed (100000)")
    p.add_argument("--seeds", type=int, default=2, help="seeds, vmapped (2)")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="more config overrides")
    p.add_argument("--out", required=True,
                   help="result folder, e.g. experiments/results/learning_check_hopper")
    a = p.parse_args(argv)
    try:
        config = check_config(cfg.load(a.config, {**cfg.parse_overrides(a.set), "total_steps": a.steps,
                                                  "num_seeds": a.seeds}))
    except cfg.ConfigError as e:
        print(f"learning_check: error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    summary = run(config, out / "run", overwrite=True, progress=False, curve=plot_curve)
    rows = read_metrics(out / "run")
    seeds = list(range(config.seed, config.seed + config.num_seeds))
    for name in ("reward_curve.png", "metrics.jsonl", "config.yaml", "summary.json"):
        folders.write_bytes(out / name, (out / "run" / name).read_bytes())
    fl = {s: first_last(rows, s) for s in seeds}
    result = {"config": a.config, "env": config.env, "algo": config.algo, "total_steps": config.total_steps,
              "seeds": seeds, "first_last_return": {str(s): v for s, v in fl.items()},
              "steps_per_second": summary["steps_per_second"], "compile_seconds": summary["compile_seconds"],
              "train_seconds": summary["train_seconds"], "device": summary["device"],
              "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}",
              "command": "python -m experiments.studies.learning_check " + " ".join(argv or sys.argv[1:])}
    folders.write_text(out / "result.json", json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0 if all(v is not None and v[1] > v[0] for v in fl.values()) else 1


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "learning_check"))
