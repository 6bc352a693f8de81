"""Train, evaluate and load a policy from Python: the library behind `oc-jax train` / `oc-jax eval`.

    python examples/api.py                       # MJX InvertedPendulum, 2 options, 150k steps
    python examples/api.py --config ppo_hopper --steps 100000 --out runs/api-hopper

1. `load` a config (a built-in name or a YAML path) with overrides, `run` it into a run folder
   (metrics.jsonl, summary.json, reward_curve.png, checkpoints/);
2. `run_eval` the saved agent (returns and per-step option traces into RUN_DIR/eval);
3. `load_agent` its parameters and drive the policy yourself, one observation at a time -- what
   another program would do with a trained agent (`OptionPolicy` below: pick an option with the
   greedy policy over options, act with its mean action, switch when its termination fires).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from oc_jax.core.agent import act_once
from oc_jax.core.config import load
from oc_jax.envs import make_env
from oc_jax.report.agent import load_agent
from oc_jax.report.evaluate import run_eval
from oc_jax.report.plots import plot_curve
from oc_jax.run.runner import run


class OptionPolicy:
    """A trained agent as a plain function: `action, option = policy(obs, option, rng)`.

    obs [D] raw env observation; option [] int (-1 at an episode's start); returns the action [A]
    in [-1, 1] and the option that produced it (pass it back with the next observation).
    """

    def __init__(self, run_dir: str, seed: int | None = None):
        self.saved = saved = load_agent(run_dir, seed)  # no env built, nothing compiled
        hp = saved.config.hparams()

        @jax.jit
        def step(obs: jax.Array, option: jax.Array, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
            # the greedy option (switching where beta fires) and its mean action
            action, option = act_once(saved.agent, hp, obs[None], option[None], rng)
            return jnp.clip(action[0], -1.0, 1.0), option[0]

        self._step = step

    def __call__(self, obs, option, rng):
        return self._step(jnp.asarray(obs, jnp.float32), jnp.asarray(option, jnp.int32), rng)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description="train, evaluate and load a policy")
    p.add_argument("--config", default=None, help="built-in name or YAML path (default: the defaults)")
    p.add_argument("--steps", type=int, default=None, help="total_steps override")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default="runs/api-example")
    p.add_argument("--episodes", type=int, default=5)
    a = p.parse_args(argv)

    from oc_jax.core.config import parse_overrides

    overrides = parse_overrides(a.set) | ({"total_steps": a.steps} if a.steps else {})
    config = load(a.config, overrides)                                  # 1. config -> train
    summary = run(config, a.out, overwrite=True, progress=False, curve=plot_curve)
    print(f"trained: {summary['steps_per_second']:.0f} env steps/s, final return "
          f"{summary['final_return']}")
    ev = run_eval(a.out, episodes=a.episodes, deterministic=True, overwrite=True)  # 2. evaluate
    print(f"eval: return {ev['return_mean']:.1f} +- {ev['return_std']:.1f} over {ev['episodes']} episodes")

    policy = OptionPolicy(a.out)                                        # 3. load, act elsewhere
    env = make_env(config.env, config.episode_length)  # or any env with the same sizes
    state = jax.jit(env.reset)(jax.random.PRNGKey(1))
    env_step = jax.jit(env.step)
    option, total, rng = -1, 0.0, jax.random.PRNGKey(2)
    for _ in range(config.episode_length):
        rng, k = jax.random.split(rng)
        action, option = policy(state.obs, option, k)
        state = env_step(state, action)
        total += float(state.reward)
        if bool(state.terminated | state.truncated):
            break
    print(f"one episode with the loaded policy: return {total:.1f}")
    return {"summary": summary, "eval": ev, "episode_return": total, "policy": policy}


if __name__ == "__main__":
    main()
