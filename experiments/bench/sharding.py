"""Sharding benchmark: the cost of the sharded code path on one device, and scaling over N devices.

Three measurements (`--modes`), each training steps/s after compilation (median over `--reps` timed
chunks, every chunk `block_until_ready`), rows written as JSON (and markdown with --md) as they come:

* overhead -- on one device: the unsharded program (`jax.jit(jax.vmap(train_chunk))`, the runner
              before sharding) against the sharded path (`oc_jax.run.sharding.shard_trainer` on a 1 x 1
              mesh); timed chunks alternate A, B, A, B so drift hits both. Also says whether the two
              optimised programs have the same HLO opcode counts. Goal: sharded >= 0.98 x unsharded.
* seeds    -- seed-sharded sweep at fixed seeds per device: for n in --devices, n x
              --seeds-per-device seeds on n devices (mesh n x 1). Efficiency = sps(n) / (n sps(1)).
              With --check, the n-device sweep's metrics are compared with the same seeds on 1 device.
* envs     -- one run, env-sharded (data parallel) at fixed envs per device: n x --envs-per-device
              envs (horizon = envs x rollout length, same minibatch count) on n devices (mesh 1 x n).
              Also reports per-device flops relative to n = 1: 1.00 when nothing is computed
              redundantly (per-device work is fixed); above 1 if part of the update were replicated.

CPU: `--cpu-devices N` forces N host devices (XLA_FLAGS=--xla_force_host_platform_device_count=N,
set before jax starts). Examples:

    python -m experiments.bench sharding --modes overhead --env walker2d --num-envs 1024   # 1 GPU
    python -m experiments.bench sharding --modes seeds envs --devices 1 2 4 8 --env walker2d \\
        --seeds-per-device 4 --envs-per-device 1024 --check                               # N GPUs
    python -m experiments.bench sharding --cpu-devices 2 --modes seeds envs --devices 1 2 \\
        --env inverted_pendulum --seeds-per-device 2 --envs-per-device 32                  # CPU
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import statistics
import sys
import time

import jax
import numpy as np

from oc_jax.core.config import Config
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.registry import check_config
from oc_jax.run import folders, sharding

A = argparse.Namespace()  # the parsed arguments, set by `main`


def _args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--modes", nargs="+", default=["overhead", "seeds", "envs"],
                   choices=["overhead", "seeds", "envs"])
    p.add_argument("--env", default="inverted_pendulum")
    p.add_argument("--num-options", type=int, default=2)
    p.add_argument("--num-envs", type=int, default=64, help="overhead mode: envs per seed")
    p.add_argument("--seeds", type=int, default=1, help="overhead mode: seeds")
    p.add_argument("--devices", type=int, nargs="+", default=[1, 2], help="device counts to scale over")
    p.add_argument("--seeds-per-device", type=int, default=2)
    p.add_argument("--envs-per-device", type=int, default=64)
    p.add_argument("--envs-for-seeds", type=int, default=None,
                   help="seeds mode: envs per seed (default --envs-per-device)")
    p.add_argument("--rollout-length", type=int, default=64)
    p.add_argument("--num-minibatches", type=int, default=32)
    p.add_argument("--update-epochs", type=int, default=10)
    p.add_argument("--iters-per-chunk", type=int, default=2)
    p.add_argument("--reps", type=int, default=5, help="timed chunks per measurement (after 1 warm-up)")
    p.add_argument("--check", action="store_true", help="seeds mode: compare metrics with 1 device")
    p.add_argument("--cpu-devices", type=int, default=None, help="force N host (CPU) devices")
    p.add_argument("--out", default=None,
                   help="JSON path (default experiments/results/sharding/sharding_<dev>.json)")
    p.add_argument("--md", default=None, help="also write a markdown table here")
    return p.parse_args(argv)



def _force_cpu_devices(n: int) -> None:
    """N host (CPU) devices; acts only before jax initialises its backend (the first jax.devices())."""
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                               f" --xla_force_host_platform_device_count={n}").strip()
    jax.config.update("jax_platforms", "cpu")


def make_config(num_envs: int, num_seeds: int) -> Config:
    horizon = num_envs * A.rollout_length
    return Config(env=A.env, num_options=A.num_options, num_envs=num_envs, horizon=horizon,
                  num_minibatches=A.num_minibatches, update_epochs=A.update_epochs,
                  total_steps=horizon * A.iters_per_chunk, iters_per_chunk=A.iters_per_chunk,
                  num_seeds=num_seeds)


class Program:
    """A compiled chunk with its state: `sharded` on `devices` devices, or the plain unsharded one."""

    def __init__(self, cfg: Config, devices: int | None):
        self.cfg, self.devices = cfg, devices
        tr = make_train(cfg)
        keys, hp = seed_keys(cfg.seed, cfg.num_seeds), cfg.hparams()
        t0 = time.perf_counter()
        if devices is None:
            init = jax.jit(jax.vmap(tr.init, in_axes=(0, None)))
            self.state = jax.block_until_ready(init(keys, hp))
            self.hp = hp
            self.chunk = jax.jit(jax.vmap(tr.train_chunk, in_axes=(0, None)),
                                 donate_argnums=0).lower(self.state, hp).compile()
            self.mesh = {"seed": 1, "env": 1}
        else:
            st = sharding.shard_trainer(tr, sharding.make_mesh(cfg.num_seeds, cfg.num_envs, devices))
            self.hp = st.place_hp(hp)
            self.state = jax.block_until_ready(st.init(keys, hp))
            self.chunk = st.compile_chunk(self.state, self.hp)
            self.mesh = sharding.mesh_shape(st.mesh)
        self.compile_s = time.perf_counter() - t0
        print(f"  compiled {'unsharded' if devices is None else f'mesh {self.mesh}'}: {cfg.num_seeds} "
              f"seed(s) x {cfg.num_envs} envs in {self.compile_s:.1f} s", flush=True)
        self.steps_per_chunk = cfg.num_seeds * cfg.chunk_iterations * cfg.horizon
        self.times: list[float] = []
        self.metrics: list = []

    def step(self, timed: bool = True) -> None:
        t = time.perf_counter()
        self.state, m = jax.block_until_ready(self.chunk(self.state, self.hp))
        if timed:
            self.times.append(time.perf_counter() - t)
        self.metrics.append(sharding.fetch(m))

    def sps(self) -> float:
        return self.steps_per_chunk / statistics.median(self.times)

    def flops(self) -> float | None:
        ca = self.chunk.cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        return float(ca["flops"]) if ca and "flops" in ca else None

    def ops(self) -> dict[str, int]:  # opcode histogram of the optimised program (names differ)
        counts: dict[str, int] = {}
        for op in re.findall(r"= \S+ ([a-z][a-z0-9-]*)\(", self.chunk.as_text()):
            counts[op] = counts.get(op, 0) + 1
        return counts


def timed(*progs: Program) -> None:
    for p in progs:
        p.step(timed=False)  # warm-up
    for _ in range(A.reps):
        for p in progs:  # interleaved
            p.step()


def main(argv: list[str] | None = None) -> None:
    global A
    A = _args(argv)
    check_config(Config(env=A.env))  # --env names an env the registry has, before anything runs
    if A.cpu_devices:
        _force_cpu_devices(A.cpu_devices)
    dev = jax.devices()[0]
    meta = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                device=str(dev), device_kind=getattr(dev, "device_kind", "?"), platform=dev.platform,
                device_count=jax.device_count(), cpu_devices_forced=A.cpu_devices,
                host_cpus=os.cpu_count(), jax=jax.__version__, python=platform.python_version(),
                command="python -m experiments.bench sharding "
                + " ".join(sys.argv[1:] if argv is None else argv), env=A.env, num_options=A.num_options,
                rollout_length=A.rollout_length, num_minibatches=A.num_minibatches,
                update_epochs=A.update_epochs, iters_per_chunk=A.iters_per_chunk, reps=A.reps)
    tag = f"{dev.platform}{A.cpu_devices or ''}_{datetime.date.today().isoformat()}"
    out = A.out or f"experiments/results/sharding/sharding_{tag}.json"
    rows: list[dict] = []
    print(f"{jax.device_count()} x {dev} ({meta['device_kind']}), jax {jax.__version__}", flush=True)

    def emit(row: dict) -> None:
        rows.append(row)
        print(json.dumps(row), flush=True)
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        with folders.open_output(out) as f:
            json.dump(dict(meta=meta, rows=rows), f, indent=2)
        if A.md:
            write_md(A.md, rows, meta)

    if "overhead" in A.modes:
        cfg = make_config(A.num_envs, A.seeds)
        plain, shard = Program(cfg, None), Program(cfg, 1)
        timed(plain, shard)
        emit(dict(mode="overhead", num_envs=A.num_envs, seeds=A.seeds, devices=1,
                  unsharded_sps=plain.sps(), sharded_sps=shard.sps(),
                  sharded_over_unsharded=shard.sps() / plain.sps(),
                  same_ops=plain.ops() == shard.ops(), compile_s=[plain.compile_s, shard.compile_s],
                  chunk_s_unsharded=plain.times, chunk_s_sharded=shard.times))
        del plain, shard

    for mode in [m for m in ("seeds", "envs") if m in A.modes]:
        base = None
        for n in A.devices:
            if mode == "seeds":
                cfg = make_config(A.envs_for_seeds or A.envs_per_device, n * A.seeds_per_device)
            else:
                cfg = make_config(n * A.envs_per_device, 1)
            prog = Program(cfg, n)
            timed(prog)
            row = dict(mode=mode, devices=n, mesh=prog.mesh, seeds=cfg.num_seeds, num_envs=cfg.num_envs,
                       horizon=cfg.horizon, sps=prog.sps(), compile_s=prog.compile_s,
                       chunk_s=prog.times, flops_per_device=prog.flops())
            if base is None:
                base = row
            row["speedup"] = row["sps"] / base["sps"]
            row["efficiency"] = row["sps"] / (n / base["devices"] * base["sps"])
            if base["flops_per_device"] and row["flops_per_device"]:
                row["flops_per_device_vs_first"] = row["flops_per_device"] / base["flops_per_device"]
            if mode == "seeds" and A.check and n > 1:  # same seeds, same number of chunks, 1 device
                ref = Program(cfg, 1)
                for _ in range(len(prog.metrics)):
                    ref.step(timed=False)
                diffs = [float(np.nanmax(np.abs(np.asarray(a[k], float) - np.asarray(b[k], float)),
                                         initial=0.0))
                         for a, b in zip(prog.metrics, ref.metrics) for k in a]
                row["max_abs_metric_diff_vs_1_device"] = max(diffs)
                del ref
            emit(row)
            del prog
    print(f"wrote {out}" + (f" and {A.md}" if A.md else ""))


def write_md(path: str, rows: list[dict], meta: dict) -> None:
    lines = [f"# Sharding benchmark ({meta['date']})", "",
             f"{meta['device_count']} x {meta['device']} ({meta['device_kind']}), host {meta['host_cpus']} "
             f"CPUs, jax {meta['jax']}; env {meta['env']}, {meta['num_options']} options, rollout length "
             f"{meta['rollout_length']}, {meta['update_epochs']} epochs x {meta['num_minibatches']} "
             f"minibatches, {meta['iters_per_chunk']} updates/chunk, median of {meta['reps']} chunks.", "",
             f"Command: `{meta['command']}`", ""]
    over = [r for r in rows if r["mode"] == "overhead"]
    if over:
        lines += ["| envs | seeds | unsharded steps/s | sharded (1 device) steps/s | ratio | same HLO ops |",
                  "|---:|---:|---:|---:|---:|---|"]
        lines += [f"| {r['num_envs']} | {r['seeds']} | {r['unsharded_sps']:,.0f} | {r['sharded_sps']:,.0f} | "
                  f"{r['sharded_over_unsharded']:.3f} | {r['same_ops']} |" for r in over]
        lines.append("")
    scale = [r for r in rows if r["mode"] != "overhead"]
    if scale:
        lines += ["| mode | devices | mesh (seed x env) | seeds | envs/seed | steps/s | speedup | efficiency "
                  "| flops/device vs 1 device (1.00: no redundant work) | metric diff vs 1 device |",
                  "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
        for r in scale:
            fl = r.get("flops_per_device_vs_first")
            diff = r.get("max_abs_metric_diff_vs_1_device")
            lines.append(f"| {r['mode']} | {r['devices']} | {r['mesh']['seed']} x {r['mesh']['env']} | "
                         f"{r['seeds']} | {r['num_envs']} | {r['sps']:,.0f} | {r['speedup']:.2f} | "
                         f"{r['efficiency']:.2f} | {'-' if fl is None else f'{fl:.2f}'} | "
                         f"{'-' if diff is None else f'{diff:.1e}'} |")
    folders.write_text(path, "\n".join(lines) + "\n")


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "sharding"))
