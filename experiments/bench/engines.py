"""The two physics engines of the Gymnasium v5 tasks, as same-run ratios, one JSONL row each.

Parts (`--parts`, default all):

* ``raw``      -- Walker2d-v5 raw stepping inside the compiled rollout: the wrapped env vmapped over
                  `--envs` envs (and `--seeds` seeds for the native engine), random actions, inside
                  one jitted `lax.scan` (experiments/bench/step.py's `raw_steps_per_second`), on
                  physics: native (plain loop and thread pool) and physics: mjx. Env steps/s and
                  compile seconds; ratio native / mjx.
* ``train``    -- 2-option Walker2d training at paper settings (configs/walker2d.yaml: 8 envs,
                  horizon 5000) for `--train-steps` steps through `oc-jax train`, on
                  Walker2d-v5 physics: native, Walker2d-v5 physics: mjx and the host path
                  gym:Walker2d-v5 (`--paths ... host_async`: also with gymnasium's worker
                  processes): compile s and env steps/s from each run's summary.json; ratios;
                  and, with both native and host, the ceiling row (`ceiling`): the host run's
                  seconds over the C engine path's floor (its physics callbacks plus the update).
* ``threads``  -- the C engine's callback alone (no JAX) on one thread and on the pool, per batch size.
* ``rollout``  -- one paper-setting Walker2d-v5 training rollout on the C engine: the time inside the
                  step and reset callbacks and outside them, the same rollout on a probe env, and
                  the price of one trivial host callback from a compiled loop.
* ``default``  -- `oc-jax train` with no arguments: its compile seconds and env steps/s.

    python -m experiments.bench engines --out experiments/results/engines/engines_cpu.jsonl

Each row names the host (CPU model, cores) and the date; run it on a quiet machine, or say what ran
beside it (`--note`).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def write(out: Path, row: dict, note: str) -> None:
    import jax

    row = {**row, "device": str(jax.devices()[0]), "cpu": _cpu(), "cores": os.cpu_count(),
           "jax": jax.__version__, "note": note,
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
    out.parent.mkdir(parents=True, exist_ok=True)
    with folders.TrackedFile(out) as f:
        f.write(json.dumps(row) + "\n")
    print(json.dumps(row), flush=True)


def raw_seeds(env, seeds: int, batch: int, rollout: int, steps: int) -> tuple[float, float]:
    """`raw_steps_per_second` with the envs vmapped twice, [seeds, batch], as training vmaps seeds:
    (env steps/s over all seeds, compile s). On the C engine the whole [seeds, batch] reaches one
    callback (`vmap_method="broadcast_all"`)."""
    import time

    import jax

    keys = jax.random.split(jax.random.PRNGKey(0), seeds * batch).reshape(seeds, batch, -1)
    state = jax.block_until_ready(jax.jit(jax.vmap(jax.vmap(env.reset)))(keys))
    n_rollouts = max(1, steps // rollout)

    def run(s, key):
        def f(s, k):
            a = jax.random.uniform(k, (seeds, batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(jax.vmap(env.step))(s, a), None

        def one_rollout(s, k):
            s = jax.vmap(jax.vmap(env.begin_rollout))(s)
            return jax.lax.scan(f, s, jax.random.split(k, rollout))[0], None

        return jax.lax.scan(one_rollout, s, jax.random.split(key, n_rollouts))[0]

    t0 = time.perf_counter()
    run = jax.jit(run).lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(run(state, jax.random.PRNGKey(1)))  # warm-up
    t = time.perf_counter()
    jax.block_until_ready(run(state, jax.random.PRNGKey(2)))
    return n_rollouts * rollout * batch * seeds / (time.perf_counter() - t), compile_s


RAW_ROWS = ("native_1thread", "native_threads", "native_seeds_threads", "mjx")


def raw(out: Path, task: str, envs: int, seeds: int, steps: int, mjx_steps: int, note: str,
        which: tuple[str, ...] = RAW_ROWS) -> None:
    from experiments.bench.step import raw_steps_per_second
    from oc_jax.envs import make_env

    cores = os.cpu_count() or 1
    rows = {}
    # (row name, physics, threads, seeds): the C engine on one thread and on a thread pool of one
    # thread per core (every batch split), the C engine with seeds x envs vmapped, and MJX
    for name, physics, threads, n_seeds in (
            ("native_1thread", "native", 1, 1), ("native_threads", "native", cores, 1),
            ("native_seeds_threads", "native", cores, seeds), ("mjx", "mjx", None, 1)):
        if name not in which:
            continue
        env = make_env(task, physics=physics)
        if physics == "native":  # the process's one engine: set its thread use for this row
            e = env.unwrapped.engine
            e.threads, e.threads_from = threads, 1
        rollout = 128
        n = steps if physics == "native" else mjx_steps
        if n_seeds > 1:
            sps, compile_s = raw_seeds(env, n_seeds, envs, rollout, n)
        else:
            sps, compile_s = raw_steps_per_second(env, envs, rollout, steps=n)
        rows[name] = sps
        write(out, {"part": "raw", "env": task, "engine": physics, "row": name, "seeds": n_seeds,
                    "envs": envs, "threads": threads, "steps_per_env": max(1, n // rollout) * rollout,
                    "env_steps_per_s": round(sps, 1), "compile_s": round(compile_s, 2)}, note)
    if not {"native_1thread", "mjx"} <= set(rows):
        return
    write(out, {"part": "raw", "env": task, "ratio": "native/mjx",
                "native_1thread_over_mjx": round(rows["native_1thread"] / rows["mjx"], 2),
                **{f"{k}_over_mjx": round(rows[k] / rows["mjx"], 2)
                   for k in ("native_threads", "native_seeds_threads") if k in rows}}, note)


def threads(out: Path, task: str, batches: list[int], steps: int, note: str) -> None:
    """The C engine's callback alone (no JAX): env steps/s on one thread and on the pool, per batch
    size -- where the thread pool starts to pay (`OC_JAX_NATIVE_THREADS_FROM`)."""
    import time

    import numpy as np

    from oc_jax.envs.native import NativeEngine
    from oc_jax.envs.tasks import TASKS

    cores = os.cpu_count() or 1
    for batch in batches:
        got = {}
        for k in (1, cores):
            e = NativeEngine(TASKS[task], threads=k, threads_from=1)
            st, _ = e.reset(np.zeros((batch, e.m.nq), np.float32), np.zeros((batch, e.m.nv), np.float32))
            u = np.random.default_rng(0).uniform(-1, 1, (batch, e.m.nu)).astype(np.float32)
            st = e.step(st, u)[0]
            reps = max(4, steps // batch)
            t = time.perf_counter()
            for _ in range(reps):
                st = e.step(st, u)[0]
            got[k] = reps * batch / (time.perf_counter() - t)
        write(out, {"part": "threads", "env": task, "envs": batch,
                    "callback_env_steps_per_s_1thread": round(got[1], 1),
                    f"callback_env_steps_per_s_{cores}threads": round(got[cores], 1),
                    "threads_over_1": round(got[cores] / got[1], 2)}, note)


def _timed_rollouts(cfg, reps: int = 1) -> tuple[float, dict, object]:
    """Wall s of `reps` rollouts of `cfg` (jitted alone, after a warm-up rollout) and, on the C
    engine, {"step" | "reset": [calls, s]}: the time spent inside the engine's step and reset (the
    physics, the task's numpy and the thread hand-offs: everything of the callbacks but jax's
    hand-over)."""
    import time

    import jax

    from oc_jax.core.rollout import rollout
    from oc_jax.core.train import make_train

    tr = make_train(cfg)
    nets, hp = tr.nets, cfg.hparams()
    eng = getattr(tr.env.unwrapped, "engine", None)
    spent = {"step": [0, 0.0], "reset": [0, 0.0]}
    if eng is not None:
        for name in spent:
            real = getattr(eng, name)

            def spy(*a, real=real, name=name):
                t = time.perf_counter()
                o = real(*a)
                spent[name][0] += 1
                spent[name][1] += time.perf_counter() - t
                return o

            setattr(eng, name, spy)
    try:
        state = jax.jit(tr.init)(jax.random.PRNGKey(0), hp)
        roll = jax.jit(lambda s, k: rollout(tr.env, nets, s.params, hp, s.actor, k, cfg.rollout_length))
        jax.block_until_ready(roll(state, jax.random.PRNGKey(1)))
        for v in spent.values():
            v[:] = [0, 0.0]
        t = time.perf_counter()
        for i in range(reps):
            jax.block_until_ready(roll(state, jax.random.PRNGKey(2 + i)))
        dt = time.perf_counter() - t
    finally:
        if eng is not None:  # the engine is the process's one: put its methods back
            del eng.step, eng.reset
    return dt, spent, cfg


def _trivial_callback_ms(shape: tuple[int, ...], n: int) -> float:
    """The price (ms) of one trivial host callback (identity on a uint32 array of `shape`) from a
    compiled loop: a jitted scan of n steps, timed after a warm-up run."""
    import time

    import jax
    import jax.numpy as jnp

    def f(x):
        return x

    def body(c, _):
        return jax.pure_callback(f, jax.ShapeDtypeStruct(c.shape, c.dtype), c,
                                 vmap_method="broadcast_all") + 1, None

    g = jax.jit(lambda c: jax.lax.scan(body, c, None, length=n)[0])
    x = jnp.zeros(shape, jnp.uint32)
    jax.block_until_ready(g(x))
    t = time.perf_counter()
    jax.block_until_ready(g(x))
    return 1e3 * (time.perf_counter() - t) / n


def rollout_split(out: Path, config: str, note: str) -> None:
    """Where one training rollout's time goes on the C engine: the rollout of `config` (e.g. the
    paper's walker2d: 625 steps x 8 envs) jitted alone, with the time spent inside the step and reset
    callbacks' Python functions counted; the same rollout on a probe env (no physics, no callback);
    and a trivial `pure_callback` (identity on a [8, 60] uint32 array) in a jitted scan of 625 steps,
    the price of one host callback from a compiled loop on this machine."""
    from oc_jax.core.config import load, parse_overrides
    from oc_jax.envs.registry import check_config

    dt, spent, cfg = _timed_rollouts(check_config(load(config)))
    dt_probe, _, _ = _timed_rollouts(load(config, parse_overrides(["env=probe_counter"])))

    trivial_ms = _trivial_callback_ms((8, 60), 625)
    n = cfg.rollout_length
    write(out, {"part": "rollout", "config": config, "env": cfg.env, "envs": cfg.num_envs, "steps": n,
                "rollout_s": round(dt, 2), "ms_per_step": round(1e3 * dt / n, 2),
                "step_callbacks_s": round(spent["step"][1], 2),
                "reset_callbacks_s": round(spent["reset"][1], 2),
                "outside_callbacks_s": round(dt - spent["step"][1] - spent["reset"][1], 2),
                "probe_env_rollout_s": round(dt_probe, 3), "trivial_callback_ms": round(trivial_ms, 3),
                "load_average": os.getloadavg()[0]}, note)


def _train(args: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "oc_jax", "train", *args, "--out", f"{d}/run", "--no-progress"]
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(p.stderr[-2000:])
        return json.loads(Path(f"{d}/run/summary.json").read_text())


def train(out: Path, steps: int, paths: list[str], note: str, seeds: int = 1) -> None:
    got = {}
    sets_of = {"native": ["env=Walker2d-v5", "physics=native"], "mjx": ["env=Walker2d-v5", "physics=mjx"],
               "host": ["env=gym:Walker2d-v5", "physics=auto"],
               "host_async": ["env=gym:Walker2d-v5", "physics=auto", "host_vector=async"]}
    for name in paths:
        sets = sets_of[name]
        # one update per compiled chunk, so `steps` / horizon updates all count (compile is separate)
        s = _train(["--config", "walker2d", "--seeds", str(seeds), "--set", *sets,
                    f"total_steps={steps}", "iters_per_chunk=1", "checkpoint_every=0"])
        got[name] = s
        row = {"part": "train", "path": name, "config": "walker2d", "set": sets,
               "num_options": s.get("num_options"), "seeds": seeds, "env_steps": s["env_steps_per_seed"],
               "compile_s": s["compile_seconds"], "train_s": s["train_seconds"],
               "env_steps_per_s": s["steps_per_second"]}
        if "host" in s:
            row["host_acting_s"] = s["host"]["acting_seconds"]
            row["host_update_s"] = s["host"]["update_seconds"]
        write(out, row, note)
    if "native" in got:
        n = got["native"]["steps_per_second"]
        write(out, {"part": "train", "ratio": "native/mjx, native/host",
                    **{f"native_over_{k}": round(n / got[k]["steps_per_second"], 2)
                       for k in got if k != "native"}}, note)
    if "native" in got and "host" in got:
        ceiling(out, steps, got["native"], got["host"], note)


def ceiling(out: Path, steps: int, native: dict, host: dict, note: str) -> None:
    """The most the C engine path could gain over the host path in this run: the host run's train
    seconds over the C engine path's floor, the sum of
    * the seconds inside the C engine's step and reset for the same env steps (`_timed_rollouts`,
      this process, the same thread rule): physics, the task's numpy, the thread hand-offs;
    * one trivial host callback's price per step (`_trivial_callback_ms`, the operand's shape);
    * the same rollouts on a probe env (the policy, the sampling and the loop, no physics);
    * the host run's own update seconds (the same compiled update).
    The floor leaves out what jax spends on a real callback beyond a trivial one, the metrics and
    the final checkpoint, so the native path cannot beat `native_ceiling_over_host` without
    a faster physics step, a cheaper callback or a faster update."""
    from oc_jax.core.config import load, parse_overrides
    from oc_jax.core.train import make_train

    cfg = load("walker2d", parse_overrides(["env=Walker2d-v5", "physics=native"]))
    n_roll = max(1, steps // cfg.horizon)
    dt, spent, _ = _timed_rollouts(cfg, n_roll)
    engine_s = spent["step"][1] + spent["reset"][1]
    calls = n_roll * cfg.rollout_length  # one callback per step (`NativeEnv.step_and_reset`)
    e = make_train(cfg).env.unwrapped.engine  # its operand: state, ctrl, reset noise, `ends`
    width = 2 * e.width + e.m.nu + e.m.nq + e.m.nv + 1
    handover_s = calls * _trivial_callback_ms((cfg.num_envs, width), cfg.rollout_length) / 1e3
    probe_s, _, _ = _timed_rollouts(load("walker2d", parse_overrides(["env=probe_counter"])), n_roll)
    update_s = host["host"]["update_seconds"]
    floor = engine_s + handover_s + probe_s + update_s
    write(out, {"part": "train", "ceiling": "host train s / (C engine + hand-over + policy + update s)",
                "env_steps": n_roll * cfg.horizon, "native_rollouts_s": round(dt, 2),
                "native_engine_s": round(engine_s, 2), "callback_handover_s": round(handover_s, 2),
                "probe_env_rollouts_s": round(probe_s, 2), "host_update_s": update_s,
                "native_floor_s": round(floor, 2), "native_train_s": native["train_seconds"],
                "host_train_s": host["train_seconds"],
                "native_over_host": round(host["train_seconds"] / native["train_seconds"], 2),
                "native_ceiling_over_host": round(host["train_seconds"] / floor, 2),
                "load_average": os.getloadavg()[0]}, note)


def default(out: Path, note: str) -> None:
    s = _train([])
    write(out, {"part": "default", "env": s["env"], "compile_s": s["compile_seconds"],
                "train_s": s["train_seconds"], "env_steps_per_s": s["steps_per_second"],
                "final_return": s["final_return"]}, note)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "experiments/results/engines/engines_cpu.jsonl")
    ap.add_argument("--parts", nargs="+", default=["raw", "threads", "rollout", "train", "default"],
                    choices=["raw", "threads", "rollout", "train", "default"])
    ap.add_argument("--task", default="Walker2d-v5", help="the raw and threads parts' task")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--rows", nargs="+", default=list(RAW_ROWS), choices=RAW_ROWS,
                    help="the raw part's rows (a GPU machine: mjx)")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--raw-steps", type=int, default=512, help="steps per env, C engine")
    ap.add_argument("--mjx-steps", type=int, default=128, help="steps per env, MJX")
    ap.add_argument("--thread-batches", type=int, nargs="+", default=[1, 2, 4, 8, 16, 64])
    ap.add_argument("--train-steps", type=int, default=15_000, help="3 updates of horizon 5000")
    ap.add_argument("--train-seeds", type=int, default=1, help="vmapped seeds of the train part")
    ap.add_argument("--paths", nargs="+", default=["native", "mjx", "host"],
                    choices=["native", "mjx", "host", "host_async"],
                    help="host_async: the host path with gymnasium's worker processes")
    ap.add_argument("--note", default="")
    a = ap.parse_args(argv)
    import oc_jax  # noqa: F401  (XLA:CPU flag before jax initialises)

    if "raw" in a.parts:
        raw(a.out, a.task, a.envs, a.seeds, a.raw_steps, a.mjx_steps, a.note, tuple(a.rows))
    if "threads" in a.parts:
        threads(a.out, a.task, a.thread_batches, 2048, a.note)
    if "rollout" in a.parts:
        rollout_split(a.out, "walker2d", a.note)
    if "train" in a.parts:
        train(a.out, a.train_steps, a.paths, a.note, a.train_seeds)
    if "default" in a.parts:
        default(a.out, a.note)
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "engines"))
