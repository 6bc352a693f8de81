"""Throughput benchmark: our training steps/s against the raw env-stepping ceiling, in one process.

For each (env, num_envs, seeds, num_options) it measures, on the same device:
  * ceiling -- raw stepping of the same wrapped, vmapped env (seeds x envs) with random actions
               inside a jitted `lax.scan` (env steps/s, after compilation);
  * ours    -- full training (rollout + update) steps/s of `train_chunk` after compilation, with
               the compile time reported separately.
and prints a table with the ratio ours/ceiling, writing the rows as JSON.

    python experiments/bench.py --env inverted_pendulum --num-envs 8 128 --seeds 1 --out bench.json
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp

import oc_jax  # noqa: F401  (XLA:CPU flag before jax initialises)
from oc_jax.config import Config
from oc_jax.envs import make_env
from oc_jax.train import make_train, seed_keys


def raw_steps_per_second(env_name: str, num_envs: int, seeds: int, steps: int = 200) -> float:
    env = make_env(env_name)
    batch = seeds * num_envs
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))

    @jax.jit
    def run(state, key):
        def f(s, k):
            a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(f, state, jax.random.split(key, steps))[0]

    jax.block_until_ready(run(state, jax.random.PRNGKey(1)))
    t = time.perf_counter()
    jax.block_until_ready(run(state, jax.random.PRNGKey(2)))
    return steps * batch / (time.perf_counter() - t)


def train_steps_per_second(cfg: Config, repeats: int = 2) -> tuple[float, float]:
    tr = make_train(cfg)
    hp = cfg.hparams()
    t0 = time.perf_counter()
    state = jax.block_until_ready(
        jax.jit(jax.vmap(tr.init, in_axes=(0, None)))(seed_keys(0, cfg.num_seeds), hp))
    chunk = jax.jit(jax.vmap(tr.train_chunk, in_axes=(0, None))).lower(state, hp).compile()
    compile_s = time.perf_counter() - t0
    state, _ = jax.block_until_ready(chunk(state, hp))  # warm-up
    t = time.perf_counter()
    for _ in range(repeats):
        state, m = chunk(state, hp)
    jax.block_until_ready(m)
    dt = time.perf_counter() - t
    return repeats * cfg.chunk_iterations * cfg.horizon * cfg.num_seeds / dt, compile_s


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--env", nargs="+", default=["inverted_pendulum"])
    p.add_argument("--num-envs", nargs="+", type=int, default=[8])
    p.add_argument("--seeds", nargs="+", type=int, default=[1])
    p.add_argument("--options", nargs="+", type=int, default=[2])
    p.add_argument("--rollout-length", type=int, default=256, help="steps per env per update")
    p.add_argument("--iters-per-chunk", type=int, default=2)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    rows = []
    print(f"device: {jax.devices()[0]} (jax {jax.__version__})")
    print(f"{'env':18s} {'envs':>6s} {'seeds':>5s} {'opts':>4s} {'ceiling/s':>11s} {'ours/s':>11s} "
          f"{'ratio':>6s} {'compile s':>9s}")
    for env in a.env:
        for n in a.num_envs:
            for s in a.seeds:
                ceiling = raw_steps_per_second(env, n, s)
                for o in a.options:
                    horizon = n * a.rollout_length
                    cfg = Config(env=env, num_options=o, num_envs=n, horizon=horizon,
                                 num_minibatches=32, total_steps=horizon * a.iters_per_chunk * 4,
                                 num_seeds=s, iters_per_chunk=a.iters_per_chunk)
                    ours, comp = train_steps_per_second(cfg)
                    row = dict(env=env, num_envs=n, seeds=s, num_options=o, ceiling_sps=ceiling,
                               train_sps=ours, ratio=ours / ceiling, compile_s=comp,
                               device=str(jax.devices()[0]), jax=jax.__version__)
                    rows.append(row)
                    print(f"{env:18s} {n:6d} {s:5d} {o:4d} {ceiling:11.0f} {ours:11.0f} "
                          f"{ours / ceiling:6.2f} {comp:9.1f}", flush=True)
                    if a.out:  # rewritten after every row, so a cut-off run keeps what it measured
                        with open(a.out, "w") as f:
                            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend after the flag is set
    main()
