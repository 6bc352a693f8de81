"""Where one paper-setting iteration spends its time: the rollout, the target computation
(`learner.prepare`) and the K x M minibatch loop (`learner.update` less `prepare`), each jitted and
timed on its own (best of --reps after a warm-up), plus one minibatch step alone.

    python -m experiments.bench profile --config configs/walker2d.yaml configs/inverted_pendulum.yaml \\
        --out experiments/results/profile/cpu.jsonl

Each row (one per config; `default` is the built-in config of a bare `oc-jax train`) is appended to
OUT as soon as it is measured, with the host's 1-minute load average at the end of the row.

Before/after an update change (`--baseline FILE`, a learner.py of an earlier commit, e.g. from
`git show COMMIT:oc_jax/core/learner.py > /tmp/learner_before.py`): both updates are compiled in one
process and timed alternately (best of --reps), so both see the same machine state; the row holds
each one's per-minibatch-step time (the update less `prepare`, over K x M steps) and their ratio.

    python -m experiments.bench profile --baseline /tmp/learner_before.py --config default \
        configs/inverted_pendulum.yaml --out experiments/results/profile/cpu_ab.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from oc_jax.core.config import load, parse_overrides
from oc_jax.core.learner import FlatGroups, flat_sgd_step, prepare, update
from oc_jax.core.rollout import rollout
from oc_jax.core.train import make_train
from oc_jax.envs.registry import check_config
from oc_jax.run import folders


def _compile(f, *args):
    """(compiled f, compile s) of jitted f(*args)."""
    t0 = time.perf_counter()
    c = jax.jit(f).lower(*args).compile()
    return c, time.perf_counter() - t0


def _best(c, *args, reps: int) -> float:
    """Best wall s of `reps` runs of the compiled c(*args), after one warm-up run."""
    jax.block_until_ready(c(*args))
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(c(*args))
        best = min(best, time.perf_counter() - t)
    return best


def _time(f, *args, reps: int) -> tuple[float, float]:
    """(compile s, best run s) of jitted f(*args)."""
    c, comp = _compile(f, *args)
    return comp, _best(c, *args, reps=reps)


def _setup(cfg):
    """(train, nets, hparams, initial state, compiled rollout, its compile s, one rollout batch) for a
    config. The rollout is compiled here once: compiling the same program again in this process hits
    JAX's in-memory cache, so its compile time is taken now."""
    tr = make_train(cfg)
    nets, hp = tr.nets, cfg.hparams()
    state = jax.jit(tr.init)(jax.random.PRNGKey(0), hp)
    roll = lambda s, k: rollout(tr.env, nets, s.params, hp, s.actor, k, cfg.rollout_length)  # noqa: E731
    roll, c_roll = _compile(roll, state, jax.random.PRNGKey(1))
    _, batch, _ = roll(state, jax.random.PRNGKey(1))
    return tr, nets, hp, state, roll, c_roll, batch


def profile(cfg, reps: int) -> dict:
    tr, nets, hp, state, roll, c_roll, batch = _setup(cfg)
    t_roll = _best(roll, state, jax.random.PRNGKey(1), reps=reps)
    c_prep, t_prep = _time(lambda p, b: prepare(nets, p, b, hp, cfg.advantage), state.params, batch,
                           reps=reps)
    upd = lambda p, o, b, k: update(nets, p, o, b, hp, k, cfg.update_epochs,  # noqa: E731
                                    cfg.num_minibatches, cfg.advantage)
    c_upd, t_upd = _time(upd, state.params, state.opt_state, batch, jax.random.PRNGKey(2), reps=reps)
    data = jax.jit(lambda p, b: prepare(nets, p, b, hp, cfg.advantage))(state.params, batch)
    mb = jax.tree.map(lambda x: x[: cfg.minibatch_size], data)
    fg = FlatGroups.of(state.params)  # the step `update`'s scan runs, on flat groups
    c_mb, t_mb = _time(lambda p, o, m: flat_sgd_step(nets, fg, p, o, m, hp), fg.flat(state.params),
                       fg.flat_state(state.opt_state), mb, reps=reps)
    steps = cfg.update_epochs * cfg.num_minibatches
    c_it, t_it = _time(tr.iteration, state, hp, reps=reps)
    return dict(env=cfg.env, num_options=cfg.num_options, horizon=cfg.horizon, num_envs=cfg.num_envs,
                epochs=cfg.update_epochs, minibatches=cfg.num_minibatches, minibatch=cfg.minibatch_size,
                iteration_s=t_it, rollout_s=t_roll, prepare_s=t_prep,
                minibatch_loop_s=t_upd - t_prep, per_minibatch_step_ms=1e3 * (t_upd - t_prep) / steps,
                single_sgd_step_ms=1e3 * t_mb,
                compile_s=dict(iteration=c_it, rollout=c_roll, prepare=c_prep, update=c_upd, sgd_step=c_mb),
                device=str(jax.devices()[0]), jax=jax.__version__)


def compare(cfg, baseline: str, reps: int) -> dict:
    """Per-minibatch-step ms of `update` from the learner module file `baseline` and of the current one."""
    import importlib.util

    from oc_jax.core import learner

    spec = importlib.util.spec_from_file_location("learner_baseline", baseline)
    old = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(old)
    _, nets, hp, state, _, _, batch = _setup(cfg)
    args = (state.params, state.opt_state, batch, jax.random.PRNGKey(2))
    compiled, compile_s = {}, {}
    for name, mod in (("baseline", old), ("current", learner)):
        f = lambda p, o, b, k, mod=mod: mod.update(nets, p, o, b, hp, k, cfg.update_epochs,  # noqa: E731
                                                   cfg.num_minibatches, cfg.advantage)
        t0 = time.perf_counter()
        compiled[name] = jax.jit(f).lower(*args).compile()
        compile_s[name] = time.perf_counter() - t0
        jax.block_until_ready(compiled[name](*args))
    prep = jax.jit(lambda p, b: prepare(nets, p, b, hp, cfg.advantage)).lower(state.params, batch).compile()
    jax.block_until_ready(prep(state.params, batch))
    best = dict.fromkeys([*compiled, "prepare"], float("inf"))
    for _ in range(reps):
        for name, c in [*compiled.items(), ("prepare", lambda *a: prep(a[0], a[2]))]:
            t = time.perf_counter()
            jax.block_until_ready(c(*args))
            best[name] = min(best[name], time.perf_counter() - t)
    steps = cfg.update_epochs * cfg.num_minibatches
    ms = {n: 1e3 * (best[n] - best["prepare"]) / steps for n in compiled}
    return dict(env=cfg.env, algo=cfg.algo, num_options=cfg.num_options, horizon=cfg.horizon,
                num_envs=cfg.num_envs, epochs=cfg.update_epochs, minibatches=cfg.num_minibatches,
                minibatch=cfg.minibatch_size, baseline=baseline,
                per_minibatch_step_ms_baseline=ms["baseline"], per_minibatch_step_ms=ms["current"],
                ratio=ms["current"] / ms["baseline"], update_compile_s=compile_s, reps=reps,
                device=str(jax.devices()[0]), jax=jax.__version__)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", nargs="+", default=["configs/walker2d.yaml", "configs/inverted_pendulum.yaml"])
    p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--baseline", metavar="LEARNER_PY",
                   help="A/B the update against this learner.py (per-minibatch-step time, same process)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if a.baseline and not Path(a.baseline).is_file():
        p.error(f"--baseline: no such file {a.baseline!r} (a learner.py of an earlier commit)")
    # default: oc-jax train's; every config checked before the output's folder is made
    configs = {c: check_config(load(None if c == "default" else c, parse_overrides(a.set))) for c in a.config}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for c, cfg in configs.items():
        res = compare(cfg, a.baseline, a.reps) if a.baseline else profile(cfg, a.reps)
        row = {"config": c, "load_average": __import__("os").getloadavg()[0], **res}
        with folders.TrackedFile(out) as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(lambda: (jnp.zeros(()), main())[1], "profile"))  # the backend starts after the flag
