"""What the fresh-key auto-reset costs: raw vmapped stepping of an MJX env through the full wrapper
chain (TimeLimit -> AutoReset -> EpisodeStats, as training steps it), the same chain with
`reset_pool: true` (fresh states drawn once per rollout of --rollout steps), and the chain without
AutoReset, in one process: steps/s and compile time of each.

`AutoReset` (oc_jax/envs/base.py) resets with a fresh random key every time an episode ends; under
`vmap` that means a backend reset (an `mjx.forward`) is computed on every step for every env and
selected with `jnp.where`. brax's own wrapper instead restores a cached first state (no per-step
reset, but every episode of an env starts from the same state). This measures the price of ours.

    python -m experiments.bench autoreset --env walker2d inverted_pendulum --num-envs 64 --rollout 20
"""

from __future__ import annotations

import argparse
import json
import sys

import jax

from experiments.bench.step import raw_steps_per_second
from oc_jax.envs import make_env
from oc_jax.envs.base import AutoReset
from oc_jax.run import folders


def without_autoreset(env):
    """The wrapper chain with its AutoReset layer removed (the layer above it steps the inner env)."""
    parent, e = None, env
    while not isinstance(e, AutoReset):
        parent, e = e, e.env
    if parent is None:
        return e.env
    parent.env = e.env
    return env


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", nargs="+", default=["walker2d"])
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--rollout", type=int, default=20, help="steps per rollout (200 steps in all)")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    rows = []

    def stepping(env):
        return raw_steps_per_second(env, a.num_envs, a.rollout, steps=200, reps=3)

    for name in a.env:
        full, c_full = stepping(make_env(name))
        pool, c_pool = stepping(make_env(name, reset_pool=True))
        bare, c_bare = stepping(without_autoreset(make_env(name)))
        rows.append(dict(env=name, num_envs=a.num_envs, rollout=a.rollout, device=str(jax.devices()[0]),
                         jax=jax.__version__, with_autoreset_sps=full, reset_pool_sps=pool,
                         without_sps=bare, ratio=full / bare, pool_ratio=pool / bare,
                         compile_with_s=c_full, compile_pool_s=c_pool, compile_without_s=c_bare))
        print(f"{name} x{a.num_envs}, rollout {a.rollout}: per-step reset {full:,.0f} steps/s (compile "
              f"{c_full:.1f} s), reset_pool {pool:,.0f} ({c_pool:.1f} s), no AutoReset {bare:,.0f} "
              f"({c_bare:.1f} s): {full / bare:.2f} / {pool / bare:.2f} of the last", flush=True)
        if a.out:
            with folders.open_output(a.out) as f:
                json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "autoreset"))
