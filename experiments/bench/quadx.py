"""QuadX-Waypoints throughput: the JAX twin (`quadx_waypoints`) beside host PyFlyt, in one process.

Rows (each written to --out as soon as it is measured, so a cut-off run keeps its rows):

* ``host``  -- `pyflyt:QuadX-Waypoints-v4` through the host adapter (experiments/bench/host.py's
               `bench`): raw random-action steps/s and training steps/s of configs/quadx_waypoints.yaml
               (1 env, 2 options, horizon 5000);
* ``twin-raw`` -- the wrapped twin, vmapped over seeds x envs, random actions in a jitted scan
               (experiments/bench/step.py's ceiling);
* ``twin-train`` -- full training (rollout + update) steps/s of a twin config, vmapped seeds, after
               compilation (compile time reported separately).

Every twin row carries `x_host_train`: its steps/s over the host training steps/s of the same run.

    python -m experiments.bench quadx --out experiments/results/bench_quadx_twin_cpu/cpu_bench_quadx_twin.json
    python -m experiments.bench quadx --skip-host --seeds 16 --num-envs 8 ...      # GPU: twin only
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax

from experiments.bench import host
from experiments.bench import step as bench
from oc_jax.core.config import load, parse_overrides
from oc_jax.envs.registry import check_config
from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None)
    p.add_argument("--skip-host", action="store_true", help="no host PyFlyt row (e.g. on a GPU box)")
    p.add_argument("--host-raw-steps", type=int, default=3000)
    p.add_argument("--host-iterations", type=int, default=1, help="host training iterations (x 5000)")
    p.add_argument("--seeds", type=int, nargs="+", default=[8], help="twin: seeds per program")
    p.add_argument("--num-envs", type=int, nargs="+", default=[64], help="twin: envs per seed")
    p.add_argument("--rollout", type=int, default=80, help="twin: steps per env per update")
    p.add_argument("--configs", nargs="+", default=["configs/quadx_twin.yaml"],
                   help="twin training configs (num_seeds / num_envs / horizon set per row)")
    p.add_argument("--paper", action="store_true",
                   help="also the figure configs as they are (quadx_twin 16 x 8 envs, ppo_quadx_twin)")
    args = p.parse_args(argv)
    rows: list[dict] = []
    meta = {"platform": platform.platform(), "device": str(jax.devices()[0]), "jax": jax.__version__,
            "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    host_train = None

    def emit(row):
        if host_train and "x_host_train" not in row and row.get("kind") != "host":
            sps = row.get("train_sps") or row.get("raw_sps")
            row["x_host_train"] = round(sps / host_train, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            folders.write_text(Path(args.out), json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")

    if not args.skip_host:
        r = host.bench(load(str(ROOT / "configs/quadx_waypoints.yaml")), args.host_raw_steps,
                       args.host_iterations)
        host_train = r["training_steps_per_s"]
        emit({"kind": "host", **r})

    from oc_jax.envs import make_env

    for seeds in args.seeds:
        for n in args.num_envs:
            env = make_env("quadx_waypoints")
            sps, comp = bench.raw_steps_per_second(env, seeds * n, args.rollout, steps=4 * args.rollout,
                                                   reps=2)
            emit({"kind": "twin-raw", "seeds": seeds, "num_envs": n, "raw_sps": round(sps),
                  "compile_s": round(comp, 1)})
            for path in args.configs:
                over = {"num_seeds": seeds, "num_envs": n, "horizon": n * args.rollout,
                        "num_minibatches": n * args.rollout // 80, "iters_per_chunk": 1,
                        "total_steps": 10 ** 7}
                sets = parse_overrides([f"{k}={v}" for k, v in over.items()])
                cfg = check_config(load(str(ROOT / path), sets))
                sps, comp = bench.train_steps_per_second(cfg)
                emit({"kind": "twin-train", "config": path, "algo": cfg.algo, "num_options": cfg.num_options,
                      "seeds": seeds, "num_envs": n, "horizon": cfg.horizon, "minibatch": 80,
                      "train_sps": round(sps), "compile_s": round(comp, 1)})
    if args.paper:
        for path in ("configs/quadx_twin.yaml", "configs/ppo_quadx_twin.yaml"):
            cfg = load(str(ROOT / path), parse_overrides(["iters_per_chunk=1"]))
            sps, comp = bench.train_steps_per_second(cfg)
            emit({"kind": "twin-train", "config": path, "algo": cfg.algo, "num_options": cfg.num_options,
                  "seeds": cfg.num_seeds, "num_envs": cfg.num_envs, "horizon": cfg.horizon,
                  "minibatch": cfg.horizon // cfg.num_minibatches, "train_sps": round(sps),
                  "compile_s": round(comp, 1)})
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "quadx"))
