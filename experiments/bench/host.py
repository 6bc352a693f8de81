"""Host-env throughput: raw gymnasium vector-env steps/s vs training steps/s through the adapter.

For each vector mode (sync / async) and number of envs it measures, on this machine:
  * raw      -- `HostVecEnv.step` with uniform random actions in [-1, 1] (auto-resets included);
  * acting   -- the rollout of the training program (policy step + env step through the pool's
                callback), steps/s: the time up to the update's last env step;
  * training -- rollout + the shared learner update, steps/s (what a run gets: `HostDriver.chunk`);
and prints one JSON row per setting (also written to --out).

    python -m experiments.bench host --config configs/quadx_waypoints.yaml --num-envs 1 2 \\
        --vector sync async --raw-steps 3000 --iterations 1
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from oc_jax.core.config import load, parse_overrides
from oc_jax.envs.registry import check_config
from oc_jax.run import folders


def bench(config, raw_steps: int, iterations: int) -> dict:
    from oc_jax.envs.host_pool import HostVecEnv
    from oc_jax.run.drivers import HostDriver

    env = HostVecEnv(config.env, config.num_envs, config.episode_length, config.host_vector,
                     step_timeout=config.host_step_timeout or None)
    env.reset(0)
    rng = np.random.default_rng(0)
    n = config.num_envs
    for _ in range(20):  # warm-up
        env.step(rng.uniform(-1, 1, (n, env.action_size)))
    t = time.perf_counter()
    episodes = 0
    for _ in range(raw_steps // n):
        s = env.step(rng.uniform(-1, 1, (n, env.action_size)))
        episodes += int((s.terminated | s.truncated).sum())
    raw_s = time.perf_counter() - t
    env.close()

    driver = HostDriver(config)  # what `oc-jax train` runs: the one compiled rollout + update
    driver.check(None)
    state = driver.start()
    state, _, _ = driver.chunk(state)  # warm-up (first dispatches)
    driver.timings = {"acting": 0.0, "update": 0.0}
    t = time.perf_counter()
    for _ in range(iterations):
        state, _, _ = driver.chunk(state)
    train_s = time.perf_counter() - t
    timings = driver.timings
    driver.close()
    steps = iterations * config.horizon
    raw = (raw_steps // n) * n / raw_s
    return {"env": config.env, "vector": config.host_vector, "num_envs": n,
            "raw_steps_per_s": round(raw, 1),
            "raw_mean_episode_length": round((raw_steps // n) * n / max(episodes, 1), 1),
            "acting_steps_per_s": round(steps / timings["acting"], 1),
            "training_steps_per_s": round(steps / train_s, 1),
            "update_seconds": round(timings["update"] / iterations, 2),
            "acting_overhead": round(1 - steps / timings["acting"] / raw, 3),
            "horizon": config.horizon, "platform": platform.platform()}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/quadx_waypoints.yaml")
    p.add_argument("--set", nargs="+", default=[], action="extend", metavar="KEY=VALUE")
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 2])
    p.add_argument("--vector", nargs="+", default=["sync", "async"], choices=["sync", "async"])
    p.add_argument("--raw-steps", type=int, default=3000)
    p.add_argument("--iterations", type=int, default=1, help="timed training updates per setting")
    p.add_argument("--out", help="append JSON rows here")
    a = p.parse_args(argv)
    rows = []
    for vector in a.vector:
        for n in a.num_envs:
            config = check_config(load(a.config, {**parse_overrides(a.set), "num_envs": n,
                                                  "host_vector": vector}))
            row = bench(config, a.raw_steps, a.iterations)
            rows.append(row)
            print(json.dumps(row), flush=True)
            if a.out:
                folders.write_text(Path(a.out), json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "host"))
