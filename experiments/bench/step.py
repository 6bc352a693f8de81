"""Throughput benchmark: our training steps/s against the raw env-stepping ceiling and brax's own
PPO trainer, in one process.

For each (env, num_envs, seeds, num_options) it measures, on the same device:
  * ceiling -- raw stepping of the same wrapped, vmapped env (seeds x envs) with random actions
               inside a jitted `lax.scan` (env steps/s, after compilation);
  * ours    -- full training (rollout + update) steps/s of `train_chunk` after compilation, with
               the compile time reported separately;
  * peer    -- (with --brax-ppo) `brax.training.agents.ppo.train` on the same brax env, backend
               "mjx", same num_envs: its steady-state `training/sps` (mean over the epochs after the
               second; the first two compile) and its wall time (compilation included);
  * SB3     -- (with --sb3-steps N) Stable-Baselines3 PPO (experiments/paper/sb3_ppo.py: SB3 defaults, one
               gymnasium env, CPU torch, one thread) on the gymnasium version of the env, N steps:
               its training steps/s, so the CPU comparison (ours vs brax vs SB3) is one run;
  * peak device memory of the process so far (`memory_stats()["peak_bytes_in_use"]`; None on CPU).
and prints a table with the ratios ours/ceiling and ours/brax, writing the rows as JSON (and a
markdown table with --md) after every row, so a cut-off run keeps what it measured.

    python -m experiments.bench step --env inverted_pendulum --num-envs 8 128 --seeds 1 --out bench.json

--gpu-lock PATH serialises the GPU-executing (timed) sections of several bench processes that share
one device through an exclusive file lock, so their compilations (host CPU) overlap but no timed
section shares the device with another process's execution.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import fcntl
import json
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.paper import sb3_ppo as sb3
from oc_jax.core.config import Config, load
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs import make_env
from oc_jax.envs.registry import check_config
from oc_jax.run import folders

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------------
# COMPATIBILITY SHIM (benchmark only; brax itself is not changed). brax 0.14.2's trainers call
# `jax.device_put_replicated` / `jax.device_put_sharded`, which were removed from jax (0.10). We
# define them on the `jax` module only if missing: replicate = stack the value along a new leading
# axis (one slice per device), sharded = stack the list of shards; then place the leading axis
# across the given devices (through an identity pmap).
# ---------------------------------------------------------------------------------------------
def _put_leading_axis(stacked, devices):
    # Through an identity pmap, so the arrays carry exactly the sharding that brax's pmapped
    # functions produce: a plain device_put (single-device or NamedSharding over a user mesh) makes
    # the training epoch retrace and recompile on its second call (measured: epoch 2 as slow as 1).
    return jax.pmap(lambda x: x, devices=list(devices))(stacked)


def _device_put_replicated(x, devices):
    devices = list(devices)
    return jax.tree.map(
        lambda a: _put_leading_axis(jnp.stack([jnp.asarray(a)] * len(devices)), devices), x)


def _device_put_sharded(shards, devices):
    return jax.tree.map(lambda *xs: _put_leading_axis(jnp.stack([jnp.asarray(v) for v in xs]),
                                                      devices), *shards)


if not hasattr(jax, "device_put_replicated"):
    jax.device_put_replicated = _device_put_replicated
if not hasattr(jax, "device_put_sharded"):
    jax.device_put_sharded = _device_put_sharded
# ----------------------------- end of compatibility shim -------------------------------------

_LOCK_PATH: str | None = None


def use_gpu_lock(path: str | None) -> None:
    """Serialise this process's GPU-executing sections with other processes holding `path`
    (None: no lock)."""
    global _LOCK_PATH
    _LOCK_PATH = path


@contextlib.contextmanager
def device_lock():
    """Exclusive file lock around GPU-executing sections (no-op without --gpu-lock)."""
    if _LOCK_PATH is None:
        yield
        return
    with folders.exclusive_lock(_LOCK_PATH) as f:
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def peak_bytes() -> int | None:
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001  (backends without memory stats)
        return None
    return None if not stats else stats.get("peak_bytes_in_use")


def raw_steps_per_second(env, batch: int, rollout: int, steps: int = 200,
                         reps: int = 1) -> tuple[float, float]:
    """The ceiling: random-action stepping of `env` (an `Env`, wrapped as training wraps it) vmapped
    over `batch` envs inside one jitted `lax.scan`, in rollouts of `rollout` steps each opened by
    `Env.begin_rollout` as training opens them (so `reset_pool` envs draw their pool per rollout).

    Returns (best env steps/s over `reps` timed runs after a warm-up, compile s). Shared with
    experiments/bench/autoreset.py.
    """
    with device_lock():
        state = jax.block_until_ready(
            jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch)))
    n_rollouts = max(1, steps // rollout)

    def run(s, key):
        def f(s, k):
            a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(s, a), None

        def one_rollout(s, k):
            s = jax.vmap(env.begin_rollout)(s)
            return jax.lax.scan(f, s, jax.random.split(k, rollout))[0], None

        return jax.lax.scan(one_rollout, s, jax.random.split(key, n_rollouts))[0]

    t0 = time.perf_counter()
    run = jax.jit(run).lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    best = float("inf")
    with device_lock():
        jax.block_until_ready(run(state, jax.random.PRNGKey(1)))  # warm-up
        for i in range(reps):
            t = time.perf_counter()
            jax.block_until_ready(run(state, jax.random.PRNGKey(2 + i)))
            best = min(best, time.perf_counter() - t)
    return n_rollouts * rollout * batch / best, compile_s


def timed_chunks(chunk, state, hp, n: int) -> float:
    """Wall seconds of `n` calls of the compiled `chunk(state, hp)` after one warm-up call, each
    feeding the next its state, under the device lock."""
    with device_lock():
        state, _ = jax.block_until_ready(chunk(state, hp))  # warm-up
        t = time.perf_counter()
        for _ in range(n):
            state, m = chunk(state, hp)
        jax.block_until_ready(m)
        return time.perf_counter() - t


def train_steps_per_second(cfg: Config, repeats: int = 2) -> tuple[float, float]:
    tr = make_train(cfg)
    hp = cfg.hparams()
    t0 = time.perf_counter()
    init = jax.jit(jax.vmap(tr.init, in_axes=(0, None))).lower(seed_keys(0, cfg.num_seeds), hp).compile()
    state = jax.block_until_ready(init(seed_keys(0, cfg.num_seeds), hp))
    chunk = jax.jit(jax.vmap(tr.train_chunk, in_axes=(0, None))).lower(state, hp).compile()
    compile_s = time.perf_counter() - t0
    dt = timed_chunks(chunk, state, hp, repeats)
    return repeats * cfg.chunk_iterations * cfg.horizon * cfg.num_seeds / dt, compile_s


def update_minibatches(num_envs: int) -> int:
    """Minibatches per epoch, ours and brax's alike: 32, or one per env below 32 envs (brax splits
    its batch by env: batch_size x num_minibatches == num_envs), so both take the same number of
    Adam steps of the same size per update."""
    return min(32, num_envs)


def brax_ppo(env_name: str, num_envs: int, unroll_length: int, num_timesteps: int,
             num_evals: int = 4, update_epochs: int = 10, hidden=(64, 64), seed: int = 0,
             backend: str | None = "mjx") -> dict:
    """brax's own PPO on `brax.envs.get_environment(env_name, backend="mjx")`, same num_envs.

    One training step collects num_envs x unroll_length env steps (batch_size * num_minibatches ==
    num_envs) and does `update_epochs` passes over `num_minibatches` minibatches -- the same shape
    of update as ours (`update_minibatches`, 10 epochs, 64x64 tanh MLPs through brax's factory). No
    evaluations are run (run_evals=False); `training/sps` is brax's own per-epoch figure."""
    import functools

    from brax import envs as brax_envs
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    env = brax_envs.get_environment(env_name, **({} if backend is None else dict(backend=backend)))
    num_minibatches = update_minibatches(num_envs)
    batch_size = num_envs // num_minibatches
    per_step = batch_size * num_minibatches * unroll_length
    num_timesteps = max(num_timesteps, (max(num_evals - 1, 1)) * per_step)
    sps: list[float] = []
    locked, held, wait = contextlib.ExitStack(), [], [0.0]

    def progress(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    def hold_device(step, *_):  # called before the first epoch: take the GPU for the whole run
        if step == 0 and not held:
            t_wait = time.perf_counter()
            held.append(locked.enter_context(device_lock()))
            wait[0] = time.perf_counter() - t_wait

    t = time.perf_counter()
    try:
        ppo.train(environment=env, num_timesteps=num_timesteps, num_envs=num_envs,
                  episode_length=1000, action_repeat=1, unroll_length=unroll_length,
                  batch_size=batch_size, num_minibatches=num_minibatches,
                  num_updates_per_batch=update_epochs, learning_rate=3e-4, entropy_cost=0.0,
                  discounting=0.99, gae_lambda=0.95, clipping_epsilon=0.2,
                  normalize_observations=False, num_evals=num_evals, run_evals=False,
                  network_factory=functools.partial(ppo_networks.make_ppo_networks,
                                                    policy_hidden_layer_sizes=hidden,
                                                    value_hidden_layer_sizes=hidden,
                                                    activation=jnp.tanh),
                  seed=seed, progress_fn=progress, policy_params_fn=hold_device)
    finally:
        locked.close()
    wall = time.perf_counter() - t - wait[0]  # not counting the wait for --gpu-lock
    # Steady state = the epochs after the second: on jax 0.10/0.11 brax's pmapped training epoch
    # is compiled twice, on its first and again on its second call, with identical shapes and
    # shardings (seen with jax_log_compiles on CPU; on the GPU epoch 2 was as slow as epoch 1,
    # epoch 3 5-9x faster). Hence num_evals >= 4 (3 epochs); with fewer, the last epoch is used.
    steady = sps[2:] if len(sps) > 2 else sps[-1:]
    return dict(brax_sps=float(np.mean(steady)) if steady else None, brax_sps_epochs=sps,
                brax_sps_last=sps[-1] if sps else None, brax_wall_s=wall,
                brax_lock_wait_s=wait[0], brax_num_timesteps=num_timesteps,
                brax_unroll_length=unroll_length, brax_batch_size=batch_size,
                brax_num_minibatches=num_minibatches)


SB3_ENVS = {"inverted_pendulum": "gym:InvertedPendulum-v5", "walker2d": "gym:Walker2d-v5"}


def sb3_ppo(env_name: str, steps: int) -> dict:
    """SB3 PPO steps/s on the gymnasium version of `env_name` (experiments/paper/sb3_ppo.py, its defaults)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        s = sb3.run_sb3(SB3_ENVS[env_name], steps, 0, d)
    return dict(sb3_sps=s["steps_per_second"], sb3_steps=s["env_steps_per_seed"],
                sb3_env=SB3_ENVS[env_name])


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "?"


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def write_md(path: str, rows: list[dict], meta: dict) -> None:
    lines = [f"# oc-jax throughput benchmark ({meta['date']})", "",
             f"Device: {meta['device']} ({meta['device_kind']}); host {meta['host_cpus']} CPUs; "
             f"jax {meta['jax']}, brax {meta['brax']}, mujoco-mjx {meta['mjx']}; "
             f"rollout length {meta['rollout_length']}, iters/chunk {meta['iters_per_chunk']}.", "",
             "| env | envs | seeds | opts | ceiling steps/s | ours steps/s | ours/ceiling | "
             "brax PPO steps/s | ours/brax | SB3 PPO steps/s | ours/SB3 | compile s | brax wall s | "
             "peak MiB |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        pk = None if r.get("peak_bytes") is None else r["peak_bytes"] / 2**20
        opts = "PPO" if r.get("algo") == "ppo" else r["num_options"]
        lines.append(f"| {r['env']} | {r['num_envs']} | {r['seeds']} | {opts} | "
                     f"{_fmt(r['ceiling_sps'], ',.0f')} | {_fmt(r['train_sps'], ',.0f')} | "
                     f"{_fmt(r['ratio'], '.2f')} | {_fmt(r.get('brax_sps'), ',.0f')} | "
                     f"{_fmt(r.get('ours_over_brax'), '.2f')} | {_fmt(r.get('sb3_sps'), ',.0f')} | "
                     f"{_fmt(r.get('ours_over_sb3'), '.1f')} | {_fmt(r['compile_s'], '.1f')} | "
                     f"{_fmt(r.get('brax_wall_s'), '.1f')} | {_fmt(pk, ',.0f')} |")
    folders.write_text(path, "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--env", nargs="+", default=["inverted_pendulum"])
    p.add_argument("--num-envs", nargs="+", type=int, default=[8])
    p.add_argument("--seeds", nargs="+", type=int, default=[1])
    p.add_argument("--options", nargs="+", default=["2"],
                   help="option counts of the option agent, and/or 'ppo' for our PPO baseline "
                        "(configs/ppo_<env>.yaml's techniques at the benchmark's shape)")
    p.add_argument("--rollout-length", type=int, default=256, help="steps per env per update")
    p.add_argument("--iters-per-chunk", type=int, default=2)
    p.add_argument("--brax-ppo", action="store_true", help="also run brax's PPO trainer (peer)")
    p.add_argument("--brax-timesteps", type=int, default=300_000)
    p.add_argument("--brax-evals", type=int, default=4, help="brax num_evals (epochs = this - 1)")
    p.add_argument("--brax-unroll", type=int, default=None, help="default: --rollout-length")
    p.add_argument("--sb3-steps", type=int, default=0,
                   help="also run SB3 PPO (sb3 extra) for this many steps per env (0: skip)")
    p.add_argument("--gpu-lock", default=None, help="file lock shared by concurrent bench runs")
    p.add_argument("--out", default=None)
    p.add_argument("--md", default=None, help="also write a markdown table here")
    a = p.parse_args(argv)
    for env in a.env:  # each --env names an env the registry has, before anything runs
        check_config(Config(env=env))
    if a.sb3_steps and (bad := [e for e in a.env if e not in SB3_ENVS]):
        p.error(f"--sb3-steps: no gymnasium version of {bad}; allowed envs: {', '.join(SB3_ENVS)}")
    use_gpu_lock(a.gpu_lock)
    import brax

    dev = jax.devices()[0]
    meta = dict(date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                device=str(dev), device_kind=getattr(dev, "device_kind", "?"), jax=jax.__version__,
                brax=getattr(brax, "__version__", "?"), mjx=_version("mujoco-mjx"),
                host_cpus=__import__("os").cpu_count(), python=platform.python_version(),
                rollout_length=a.rollout_length, iters_per_chunk=a.iters_per_chunk)
    rows = []
    print(f"device: {dev} {meta['device_kind']} (jax {jax.__version__})")
    print(f"{'env':18s} {'envs':>6s} {'seeds':>5s} {'opts':>4s} {'ceiling/s':>11s} {'ours/s':>11s} "
          f"{'ratio':>6s} {'brax/s':>11s} {'o/brax':>6s} {'compile s':>9s} {'peak MiB':>9s}")

    def emit(row):
        rows.append(row)
        pk = row.get("peak_bytes")
        opts = "ppo" if row.get("algo") == "ppo" else str(row["num_options"])
        print(f"{row['env']:18s} {row['num_envs']:6d} {row['seeds']:5d} {opts:>4s} "
              f"{_fmt(row['ceiling_sps'], '11.0f')} {_fmt(row['train_sps'], '11.0f')} "
              f"{_fmt(row['ratio'], '6.2f')} {_fmt(row.get('brax_sps'), '11.0f')} "
              f"{_fmt(row.get('ours_over_brax'), '6.2f')} {_fmt(row['compile_s'], '9.1f')} "
              f"{_fmt(None if pk is None else pk / 2**20, '9.0f')}", flush=True)
        rewrite()

    def rewrite():
        if a.out:
            with folders.open_output(a.out) as f:
                json.dump(dict(meta=meta, rows=rows), f, indent=2)
        if a.md:
            write_md(a.md, rows, meta)

    for env in a.env:
        for n in a.num_envs:
            mine = []
            for s in a.seeds:
                ceiling, _ = raw_steps_per_second(make_env(env), s * n, a.rollout_length)
                for o in a.options:
                    horizon = n * a.rollout_length
                    shape = dict(env=env, num_envs=n, horizon=horizon, num_minibatches=update_minibatches(n),
                                 total_steps=horizon * a.iters_per_chunk * 4, num_seeds=s,
                                 iters_per_chunk=a.iters_per_chunk)
                    if o == "ppo":
                        cfg = load(ROOT / "configs" / f"ppo_{env}.yaml", shape)
                    else:
                        cfg = Config(**shape, num_options=int(o))
                    ours, comp = train_steps_per_second(cfg)
                    row = dict(env=env, num_envs=n, seeds=s, num_options=cfg.num_options,
                               num_minibatches=cfg.num_minibatches,
                               algo=cfg.algo, ceiling_sps=ceiling,
                               train_sps=ours, ratio=ours / ceiling, compile_s=comp,
                               peak_bytes=peak_bytes(), device=str(dev), jax=jax.__version__)
                    mine.append(row)
                    emit(row)
            if a.brax_ppo:  # after our rows, so a failing or cut-off peer loses none of them
                try:
                    peer = brax_ppo(env, n, a.brax_unroll or a.rollout_length, a.brax_timesteps,
                                    num_evals=a.brax_evals)
                except Exception as e:  # noqa: BLE001
                    peer = dict(brax_sps=None, brax_error=f"{type(e).__name__}: {e}")
                print(f"brax PPO {env} envs={n}: sps={peer.get('brax_sps')} "
                      f"wall={peer.get('brax_wall_s')} {peer.get('brax_error', '')}", flush=True)
                for row in mine:
                    if row["seeds"] == 1:  # brax PPO trains one seed
                        row.update(peer, peak_bytes_after_brax=peak_bytes())
                        if peer.get("brax_sps"):
                            row["ours_over_brax"] = row["train_sps"] / peer["brax_sps"]
                for row in mine:
                    if row["seeds"] == 1:
                        print(f"  {env} envs={n} opts={row['num_options']}: ours/brax = "
                              f"{_fmt(row.get('ours_over_brax'), '.2f')}", flush=True)
                rewrite()
        if a.sb3_steps:  # once per env: SB3 steps one env on the host whatever num_envs is
            try:
                peer = sb3_ppo(env, a.sb3_steps)
            except Exception as e:  # noqa: BLE001
                peer = dict(sb3_sps=None, sb3_error=f"{type(e).__name__}: {e}")
            print(f"SB3 PPO {env}: sps={peer.get('sb3_sps')} {peer.get('sb3_error', '')}", flush=True)
            for row in rows:
                if row["env"] == env:
                    row.update(peer)
                    if peer.get("sb3_sps"):
                        row["ours_over_sb3"] = row["train_sps"] / peer["sb3_sps"]
            rewrite()


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(lambda: (jnp.zeros(()), main())[1], "step"))  # the backend starts after the flag
