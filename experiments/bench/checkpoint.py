"""Checkpoint overhead: time per checkpoint (orbax save of the whole training state, as `oc-jax train`
writes it) against the time of one compiled chunk, on the current device.

For a config (device env; seeds vmapped as in `oc-jax train`) it compiles `init` and `train_chunk`,
runs one warm-up chunk, then alternates `--chunks` timed chunks with checkpoint saves and one
restore, and reports: state size, chunk seconds, save / restore seconds (median), and the share
of wall time spent checkpointing at `checkpoint_every` (save / (checkpoint_every x chunk + save)).
A host env (gym:/pyflyt:) is measured the same way with one host update per "chunk" and
the host driver's `save` (agent and learner + the envs' replay record).

    python -m experiments.bench checkpoint                               # tiny CPU default
    python -m experiments.bench checkpoint --config configs/inverted_pendulum.yaml --seeds 16 \\
        --out experiments/results/bench_checkpoint/bench_checkpoint_gpu.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from oc_jax.core.config import load, parse_overrides, to_dict
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.registry import check_config, is_host_env
from oc_jax.run import folders
from oc_jax.run.drivers import HostDriver, restore_device, save_device

TINY = ["env=probe_counter", "num_envs=8", "horizon=512", "num_minibatches=8", "total_steps=51200",
        "iters_per_chunk=5", "hidden_sizes=[64,64]"]


def _nbytes(tree) -> int:
    return int(sum(np.asarray(x).nbytes for x in jax.tree.leaves(jax.device_get(tree))))


def bench_device(config, chunks: int, tmp: Path) -> dict:
    tr = make_train(config)
    hp = config.hparams()
    init = jax.jit(jax.vmap(tr.init, in_axes=(0, None)))
    chunk = jax.jit(jax.vmap(tr.train_chunk, in_axes=(0, None)), donate_argnums=0)
    t0 = time.perf_counter()
    state = jax.block_until_ready(init(seed_keys(config.seed, config.num_seeds), hp))
    compiled = chunk.lower(state, hp).compile()
    compile_s = time.perf_counter() - t0
    state, _ = jax.block_until_ready(compiled(state, hp))  # warm-up
    meta = {"env_steps": 0, "metric_rows": 0, "config": to_dict(config)}
    chunk_s, save_s = [], []
    for i in range(1, chunks + 1):
        t = time.perf_counter()
        state, m = compiled(state, hp)
        jax.device_get(m)  # as the host loop does: the chunk's metrics come to the host
        jax.block_until_ready(state)
        chunk_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        save_device(tmp, i, state, meta)  # as the device driver writes it
        save_s.append(time.perf_counter() - t)
    t = time.perf_counter()
    restore_device(tmp, jax.eval_shape(init, seed_keys(config.seed, config.num_seeds), hp))
    restore_s = time.perf_counter() - t
    return {"compile_s": compile_s, "chunk_s": chunk_s, "save_s": save_s, "restore_s": restore_s,
            "state_bytes": _nbytes(state), "updates_per_chunk": config.chunk_iterations}


def bench_host(config, chunks: int, tmp: Path) -> dict:
    """A host env through the host loop's driver (`oc_jax.run.drivers.HostDriver`): one update per
    "chunk", `save` = agent and learner + the pool's replay record, restore = rebuild and replay."""
    driver = HostDriver(config)
    t0 = time.perf_counter()
    driver.check(None)
    state = driver.start()
    compile_s = time.perf_counter() - t0
    state, _, _ = driver.chunk(state)  # warm-up
    meta = {"metric_rows": 0, "config": to_dict(config)}
    chunk_s, save_s = [], []
    try:
        for _ in range(chunks):
            t = time.perf_counter()
            state, _, _ = driver.chunk(state)
            chunk_s.append(time.perf_counter() - t)
            t = time.perf_counter()
            driver.save(tmp, int(state.iteration), state, meta)
            save_s.append(time.perf_counter() - t)
    finally:
        driver.close()
    restorer = HostDriver(config)  # restore = rebuild the envs and replay their record
    t = time.perf_counter()
    try:
        restorer.check(None)
        restorer.restore(tmp)
        restore_s = time.perf_counter() - t
    finally:
        restorer.close()
    return {"compile_s": compile_s, "chunk_s": chunk_s, "save_s": save_s, "restore_s": restore_s,
            "state_bytes": _nbytes({"p": state.params, "o": state.opt_state}),
            "updates_per_chunk": 1}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", help="YAML config (default: a tiny probe_counter config)")
    p.add_argument("--set", nargs="+", default=[], action="extend", metavar="KEY=VALUE")
    p.add_argument("--seeds", type=int, help="num_seeds (vmapped)")
    p.add_argument("--chunks", type=int, default=5, help="timed chunks (one checkpoint after each)")
    p.add_argument("--out", help="write the result row as JSON here")
    a = p.parse_args(argv)
    overrides = parse_overrides(([] if a.config else TINY) + a.set)
    if a.seeds is not None:
        overrides["num_seeds"] = a.seeds
    config = check_config(load(a.config, overrides))
    with tempfile.TemporaryDirectory() as tmp:
        fn = bench_host if is_host_env(config.env) else bench_device
        r = fn(config, a.chunks, Path(tmp))
    chunk, save = statistics.median(r["chunk_s"]), statistics.median(r["save_s"])
    every = config.checkpoint_every or 1
    row = {"env": config.env, "num_seeds": config.num_seeds, "num_envs": config.num_envs,
           "num_options": config.num_options, "horizon": config.horizon,
           "updates_per_chunk": r["updates_per_chunk"], "state_mb": round(r["state_bytes"] / 2**20, 3),
           "compile_s": round(r["compile_s"], 2), "chunk_s": round(chunk, 4),
           "save_s": round(save, 4), "save_s_all": [round(x, 4) for x in r["save_s"]],
           "restore_s": round(r["restore_s"], 4), "save_over_chunk": round(save / chunk, 4),
           "checkpoint_every": every, "overhead_share": round(save / (every * chunk + save), 4),
           "device": str(jax.devices()[0]), "platform": platform.platform()}
    print(json.dumps(row, indent=2))
    if a.out:
        folders.write_text(Path(a.out), json.dumps(row, indent=2) + "\n")


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "checkpoint"))
