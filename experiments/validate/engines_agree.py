"""MJX against the C engine on the Gymnasium v5 tasks: per-step agreement and episode statistics.

For each task MJX has (all but Humanoid-v5):

* per step  -- from the same reset key and the same random actions (uniform in [-1, 1]), the
               relative observation error max_i |o_mjx - o_native| / (1 + max_i |o_native|) at steps
               1, 5, 20 and 100 (up to the first termination of either engine);
* one step  -- the same error after one step from the *same* physics state at many states along a
               native random-action trajectory (the native state's qpos/qvel put into mjx.Data), so it
               measures the engines' per-step difference without the chaotic drift;
* episodes  -- `--episodes` episodes of the random policy on each engine (wrapped as training
               wraps them, `--episode-length` steps): mean return and length with their standard
               errors, and the difference in standard errors.

    python -m experiments.validate.engines_agree --out experiments/results/engines/agree_cpu.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]


def per_step(task_id: str, steps: int, seed: int) -> dict:
    import jax
    import jax.numpy as jnp

    from oc_jax.envs.mjx_engine import MJXTaskEnv
    from oc_jax.envs.native import NativeEnv
    from oc_jax.envs.tasks import TASKS

    nat, mx = NativeEnv(TASKS[task_id]), MJXTaskEnv(TASKS[task_id])
    rng = np.random.default_rng(seed)
    actions = jnp.asarray(rng.uniform(-1, 1, (steps, nat.action_size)), jnp.float32)

    def roll(env):
        def run(key, acts):
            s0 = env.reset(key)

            def f(s, a):
                s2 = env.step(s, a)
                return s2, (s2.obs, s2.reward, s2.terminated, s.inner)

            return jax.lax.scan(f, s0, acts)[1]

        return jax.jit(run)

    key = jax.random.PRNGKey(seed)
    on, rn, tn, inner = jax.device_get(roll(nat)(key, actions))
    om, rm, tm, _ = jax.device_get(roll(mx)(key, actions))
    end = steps
    if tn.any() or tm.any():
        end = int(min(np.argmax(tn) if tn.any() else steps, np.argmax(tm) if tm.any() else steps)) + 1
    err = np.abs(om - on).max(axis=1) / (1 + np.abs(on).max(axis=1))
    drift = {str(t): float(err[t - 1]) for t in (1, 5, 20, 100) if t <= end}
    # one step from the same state: the native states along the trajectory, into MJX
    qpos, qvel = nat.engine.qpos_qvel(np.asarray(inner[:end]))

    def one(qp, qv, a):
        d = mx.data_from(qp, qv)
        s = mx.step(mx.reset(jax.random.PRNGKey(0)).replace(inner=d), a)
        return s.obs, s.reward

    o1, r1 = jax.device_get(jax.jit(jax.vmap(one))(jnp.asarray(qpos, jnp.float32),
                                                     jnp.asarray(qvel, jnp.float32), actions[:end]))
    e1 = np.abs(o1 - on[:end]).max(axis=1) / (1 + np.abs(on[:end]).max(axis=1))
    return {"steps_compared": end, "terminations_agree": bool((tn[:end] == tm[:end]).all()),
            "drift_rel_obs_err": drift, "one_step_rel_obs_err_max": float(e1.max()),
            "one_step_rel_obs_err_median": float(np.median(e1)),
            "one_step_reward_abs_err_max": float(np.abs(r1 - rn[:end]).max())}


def episodes(task_id: str, n: int, length: int, seed: int) -> dict:
    import jax

    from oc_jax.envs import make_env

    out = {}
    for physics in ("native", "mjx"):
        env = make_env(task_id, episode_length=length, physics=physics)

        def run(key):
            s = jax.vmap(env.reset)(jax.random.split(key, n))

            def f(carry, k):
                s, done_ret, done_len, seen = carry
                a = jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1)
                s = jax.vmap(env.step)(s, a)
                first = s.done & ~seen
                done_ret = jax.numpy.where(first, s.info["episode_return"], done_ret)
                done_len = jax.numpy.where(first, s.info["episode_length"], done_len)
                return (s, done_ret, done_len, seen | s.done), None

            z = jax.numpy.zeros(n)
            (s, ret, ln, seen), _ = jax.lax.scan(f, (s, z, z, z > 1), jax.random.split(key, length))
            return ret, ln

        ret, ln = jax.device_get(jax.jit(run)(jax.random.PRNGKey(seed)))
        out[physics] = {"return_mean": float(ret.mean()), "return_se": float(ret.std() / np.sqrt(n)),
                        "length_mean": float(ln.mean()), "length_se": float(ln.std() / np.sqrt(n))}
    a, b = out["native"], out["mjx"]
    out["return_diff_in_se"] = float(abs(a["return_mean"] - b["return_mean"])
                                     / max(1e-9, np.hypot(a["return_se"], b["return_se"])))
    out["length_diff_in_se"] = float(abs(a["length_mean"] - b["length_mean"])
                                     / max(1e-9, np.hypot(a["length_se"], b["length_se"])))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "experiments/results/engines/agree_cpu.json")
    ap.add_argument("--tasks", nargs="+", default=["InvertedPendulum-v5", "Walker2d-v5", "Hopper-v5",
                                                   "HalfCheetah-v5", "Ant-v5"])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--episode-length", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    import oc_jax  # noqa: F401

    result = json.loads(a.out.read_text()) if a.out.is_file() else {}
    for t in a.tasks:
        result[t] = {"per_step": per_step(t, a.steps, a.seed),
                     "random_policy": episodes(t, a.episodes, a.episode_length, a.seed),
                     "episode_length_limit": a.episode_length}
        a.out.parent.mkdir(parents=True, exist_ok=True)
        folders.write_text(a.out, json.dumps(result, indent=1) + "\n")
        print(t, json.dumps(result[t]), flush=True)
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "engines_agree"))
