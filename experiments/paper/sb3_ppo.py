"""Stable-Baselines3 PPO on the gymnasium versions of the paper's tasks, logged like an oc-jax run.

The paper's Figure 2 is SB3's PPO (Raffin et al. 2021) on the same tasks. This runs it with SB3's
default PPO hyper-parameters (what "PPO from stable baselines 3" means without further detail:
n_steps 2048, batch 64, 10 epochs, lr 3e-4, GAE 0.95, clip 0.2, 64x64 tanh MLPs), one env, on the CPU
(torch, one thread per run), and writes a run folder that `oc-jax plot` and experiments/paper/figures.py
read like ours:

    OUT/config.yaml    env id, steps, seed, SB3 hyper-parameters, package versions
    OUT/metrics.jsonl  one row per SB3 rollout: seed, env_steps, episode_return (mean of the episodes
                       that ended in it, NaN if none), episode_length, episodes
    OUT/summary.json   status, final return, wall time, steps/s
    OUT/checkpoint.zip SB3's own model file (policy, value net, Adam state, step count), saved every
                       `save_every` rollouts; a rerun with the same OUT resumes from it

    python -m experiments.paper.sb3_ppo --env gym:InvertedPendulum-v5 --steps 500000 --seed 0 --out DIR

Resume (a rerun on an unfinished OUT) is at rollout granularity and not bit-exact: SB3 has no RNG or
env-state checkpoint, so the env is reset and the torch RNG reseeded (seed + resumed step) at the
resume point; metrics rows after the checkpoint are dropped and re-collected. A finished OUT is
left as it is.

Needs the `sb3` extra (`pip install -e '.[sb3]'`; CPU torch is enough).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from oc_jax.run import folders


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for p in ("stable-baselines3", "torch", "gymnasium", "mujoco"):
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            pass
    return out


def run_sb3(env: str, total_steps: int, seed: int, out_dir: str | Path,
            episode_length: int = 1000, save_every: int = 10) -> dict[str, Any]:
    """Train SB3 PPO on host env `env` (e.g. 'gym:Walker2d-v5') and write the run folder; resume an
    unfinished one from its checkpoint.zip (saved every `save_every` rollouts)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from oc_jax.envs.host_pool import env_factory

    torch.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary_file, ckpt = out / "summary.json", out / "checkpoint.zip"
    if summary_file.exists() and json.loads(summary_file.read_text()).get("status") == "done":
        return json.loads(summary_file.read_text())
    done = 0
    if ckpt.exists():  # resume: SB3's model file, env reset, RNG reseeded at the resume point
        model = PPO.load(ckpt, device="cpu")
        done = int(model.num_timesteps)
        vec = make_vec_env(env_factory(env, episode_length), n_envs=1, seed=seed + done)
        model.set_env(vec)
        model.set_random_seed(seed + done)
    else:
        vec = make_vec_env(env_factory(env, episode_length), n_envs=1, seed=seed)
        model = PPO("MlpPolicy", vec, seed=seed, device="cpu", verbose=0)
    hp = {k: getattr(model, k) for k in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda",
                                         "ent_coef", "vf_coef", "max_grad_norm")}
    hp["learning_rate"] = model.learning_rate
    hp["clip_range"] = model.clip_range(1.0)
    folders.write_text(out / "config.yaml", yaml.safe_dump(
        {"algo": "sb3_ppo", "env": env, "total_steps": total_steps, "seed": seed,
         "sb3_hparams": hp, "versions": _versions()}, sort_keys=False))
    rows = []
    if done and (out / "metrics.jsonl").exists():  # keep the rows up to the checkpoint
        rows = [r for r in (out / "metrics.jsonl").read_text().splitlines()
                if r.strip() and json.loads(r)["env_steps"] <= done]
    f = folders.TrackedFile(out / "metrics.jsonl", append=False)
    for r in rows:
        f.write(r + "\n")

    class Log(BaseCallback):
        def _on_rollout_start(self) -> None:
            self.rets, self.lens = [], []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:  # Monitor (added by make_vec_env) reports finished episodes
                    self.rets.append(float(info["episode"]["r"]))
                    self.lens.append(float(info["episode"]["l"]))
            return True

        def _on_rollout_end(self) -> None:
            n = len(self.rets)
            f.write(json.dumps({"seed": seed, "env_steps": int(self.num_timesteps),
                                "episode_return": sum(self.rets) / n if n else None,
                                "episode_length": sum(self.lens) / n if n else None,
                                "episodes": n}) + "\n")
            f.flush()
            self.rollouts = getattr(self, "rollouts", 0) + 1
            if self.rollouts % save_every == 0:  # atomic: a kill mid-save keeps the last file
                with folders.atomic_file(ckpt) as tmp:
                    self.model.save(tmp)
                f.mark()

    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=total_steps - done, callback=Log(),
                    reset_num_timesteps=not done)
    finally:
        f.close()
        vec.close()
    wall = time.perf_counter() - t0
    with folders.atomic_file(ckpt) as tmp:
        model.save(tmp)
    from oc_jax.run.metrics import final_returns, read_metrics

    final = final_returns(read_metrics(out), [seed])[seed]
    summary = {"status": "done", "algo": "sb3_ppo", "env": env, "seeds": [seed],
               "env_steps_per_seed": int(model.num_timesteps), "train_seconds": round(wall, 2),
               "steps_per_second": round((model.num_timesteps - done) / wall, 1),
               "resumed_from_step": done or None,
               "final_return": {str(seed): None if final is None or not math.isfinite(final) else final},
               "device": "cpu (torch, 1 thread)"}
    folders.write_text(out / "summary.json", json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True, help="host env name, e.g. gym:InvertedPendulum-v5")
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    s = run_sb3(a.env, a.steps, a.seed, a.out)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "sb3_ppo"))
