"""Sweep-shaped throughput: one program training many agents at paper settings, against two
stepping ceilings at the same batch, each row written as soon as it is measured.

For each env and agent count (seeds x option counts; several option counts are packed into one
`max_options`-wide program, num_options traced) it measures, on one device, in one process:
  * compile_s      -- tracing + compiling `init` and `train_chunk` (vmapped over the agents);
  * train_sps      -- env steps/s of `train_chunk` after one warm-up chunk, over --chunks chunks;
  * s_per_agent    -- train seconds per 500k-step agent (timed chunks extrapolated to 500k steps,
                      divided by the agents), and with compile included (s_per_agent_with_compile);
  * wrapped_sps    -- random-action stepping of our wrapped env (TimeLimit / AutoReset / stats) at
                      the same batch (agents x num_envs), rollouts as training opens them;
  * brax_raw_sps   -- brax's raw MJX env (no wrappers) vmapped at the same batch in a plain
                      `lax.scan` (the stepping ceiling);
  * peak_bytes     -- the process's peak device memory so far (None on CPU).

    python -m experiments.bench sweep --env walker2d inverted_pendulum --seeds 1 8 32 128 256 \\
        --set num_envs=250 --out experiments/results/bench_sweep/gpu

writes OUT.jsonl (one JSON row per line, appended) and OUT.md (the table so far) after every row.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from experiments.bench import step as bench
from oc_jax.core.config import load, parse_overrides
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs import make_env
from oc_jax.envs.registry import check_config
from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]
AGENT_STEPS = 500_000  # the paper's steps per agent


def lock():
    """experiments/bench/step.py's device lock (--gpu-lock): held while this process executes on the
    device."""
    return bench.device_lock()


def brax_raw_steps_per_second(name: str, batch: int, steps: int = 100) -> tuple[float, float]:
    """brax's own MJX env (no wrappers), vmapped over `batch`, random actions, in one `lax.scan` of
    `steps` steps: (env steps/s after a warm-up, compile s)."""
    from brax import envs as brax_envs

    env = brax_envs.get_environment(name, backend="mjx")
    with lock():
        keys = jax.random.split(jax.random.PRNGKey(0), batch)
        state = jax.block_until_ready(jax.jit(jax.vmap(env.reset))(keys))

    def run(s, key):
        def f(s, k):
            a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(f, s, jax.random.split(key, steps))[0]

    t0 = time.perf_counter()
    run = jax.jit(run).lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    with lock():
        jax.block_until_ready(run(state, jax.random.PRNGKey(1)))
        t = time.perf_counter()
        jax.block_until_ready(run(state, jax.random.PRNGKey(2)))
        dt = time.perf_counter() - t
    return steps * batch / dt, compile_s


def program_config(env: str, options: list[int], seeds: int, overrides: dict):
    """The paper config of `env` (configs/<env>.yaml) for `seeds` x `options` agents."""
    base = {**overrides, "num_seeds": seeds}
    if len(options) > 1:
        base.update(num_options=max(options), max_options=max(options))
    else:
        base["num_options"] = options[0]
    return check_config(load(ROOT / "configs" / f"{env}.yaml", base))


def train_row(cfg, options: list[int], seeds: int, chunks: int) -> dict:
    """Compile and time one program of seeds x options agents (option counts traced)."""
    tr = make_train(cfg)
    agents = seeds * len(options)
    keys = jnp.concatenate([seed_keys(cfg.seed, seeds)] * len(options))
    hps = [cfg.replace(num_options=k).hparams() for k in options for _ in range(seeds)]
    hp = jax.tree.map(lambda *x: jnp.stack(x), *hps)
    t0 = time.perf_counter()
    init = jax.jit(jax.vmap(tr.init)).lower(keys, hp).compile()
    compile_s = time.perf_counter() - t0
    with lock():
        state = jax.block_until_ready(init(keys, hp))
    t0 = time.perf_counter()
    chunk = jax.jit(jax.vmap(tr.train_chunk)).lower(state, hp).compile()
    compile_s += time.perf_counter() - t0
    dt = bench.timed_chunks(chunk, state, hp, chunks)
    steps = chunks * cfg.chunk_iterations * cfg.horizon * agents
    sps = steps / dt
    per_agent = AGENT_STEPS / sps  # the program's 500k-step run divided by its agents
    return dict(agents=agents, train_sps=sps, compile_s=compile_s, timed_steps=steps,
                s_per_agent=per_agent, s_per_agent_with_compile=per_agent + compile_s / agents,
                program_s_500k=AGENT_STEPS * agents / sps + compile_s)


def write_md(path: Path, rows: list[dict], meta: dict) -> None:
    def f(v, spec):
        return "" if v is None else format(v, spec)

    lines = [f"Device: {meta['device']} ({meta['device_kind']}), jax {meta['jax']}, {meta['date']}.",
             f"Command: `{meta['command']}`", "",
             "| env | options | seeds | agents | envs/agent | train steps/s | wrapped env steps/s | "
             "brax raw steps/s | train / raw | wrapped / raw | compile s | s per 500k agent | "
             "same incl. compile | peak MiB |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pk = r.get("peak_bytes")
        lines.append(
            f"| {r['env']} | {'/'.join(map(str, r['options']))} | {r['seeds']} | {r['agents']} | "
            f"{r['num_envs']} | {f(r['train_sps'], ',.0f')} | {f(r.get('wrapped_sps'), ',.0f')} | "
            f"{f(r.get('brax_raw_sps'), ',.0f')} | {f(r.get('train_over_raw'), '.2f')} | "
            f"{f(r.get('wrapped_over_raw'), '.2f')} | {f(r['compile_s'], '.1f')} | "
            f"{f(r['s_per_agent'], '.2f')} | {f(r['s_per_agent_with_compile'], '.2f')} | "
            f"{f(None if pk is None else pk / 2**20, '.0f')} |")
    folders.write_text(path, "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", nargs="+", default=["walker2d", "inverted_pendulum"])
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 8, 32, 128, 256])
    p.add_argument("--options", nargs="+", type=int, default=[2],
                   help="option counts; several are packed into one program (agents = seeds x counts)")
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override the paper config, e.g. num_envs=250 (horizon stays 5000)")
    p.add_argument("--chunks", type=int, default=2, help="timed chunks after the warm-up chunk")
    p.add_argument("--no-ceilings", action="store_true", help="skip the two stepping ceilings")
    p.add_argument("--gpu-lock", default=None, metavar="PATH",
                   help="file lock shared with other bench runs on the same device: only the sections "
                        "that execute on the device are serialised, so compilations overlap")
    p.add_argument("--out", required=True, help="output path stem: writes OUT.jsonl and OUT.md")
    a = p.parse_args(argv)
    bench.use_gpu_lock(a.gpu_lock)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dev = jax.devices()[0]
    meta = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), device=str(dev),
                device_kind=getattr(dev, "device_kind", "?"), jax=jax.__version__,
                python=platform.python_version(), host_cpus=__import__("os").cpu_count(),
                command="python -m experiments.bench sweep " + " ".join(argv or __import__("sys").argv[1:]))
    overrides = parse_overrides(a.set)
    rows: list[dict] = []
    for env in a.env:
        for s in a.seeds:
            cfg = program_config(env, a.options, s, overrides)
            row = dict(env=env, options=a.options, seeds=s, num_envs=cfg.num_envs, horizon=cfg.horizon,
                       epochs=cfg.update_epochs, minibatches=cfg.num_minibatches,
                       chunk_iterations=cfg.chunk_iterations, device=str(dev), jax=jax.__version__)
            row.update(train_row(cfg, a.options, s, a.chunks))
            batch = row["agents"] * cfg.num_envs
            if not a.no_ceilings:
                row["wrapped_sps"], row["wrapped_compile_s"] = bench.raw_steps_per_second(
                    make_env(env, cfg.episode_length, cfg.reset_pool), batch, cfg.rollout_length)
                row["brax_raw_sps"], row["brax_raw_compile_s"] = brax_raw_steps_per_second(env, batch)
                row["train_over_raw"] = row["train_sps"] / row["brax_raw_sps"]
                row["wrapped_over_raw"] = row["wrapped_sps"] / row["brax_raw_sps"]
            row["peak_bytes"] = bench.peak_bytes()
            rows.append(row)
            with folders.TrackedFile(out.with_suffix(".jsonl")) as f:
                f.write(json.dumps({**row, "meta": meta}) + "\n")
            write_md(out.with_suffix(".md"), rows, meta)
            print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}),
                  flush=True)
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "sweep"))
