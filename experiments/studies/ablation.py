"""Ablation (issue 4): from the paper's option agent to PPO, one technique at a time.

Rows (cumulative ladder; all at PPO's batch shape: horizon 2048 = num_envs x rollout, 10 epochs x 32
minibatches, so only the named technique changes between consecutive rows):

  paper OC         2 options, one-step Q_U advantage, epsilon-greedy (0.15), lr 1e-4, eta 0.01
  + lr 3e-4        PPO's learning rate
  + GAE(0.95)      option-aware lambda-returns (PPOC)
  + obs norm       running observation normalisation
  + reward norm    reward / running std of the discounted return
  + adv norm       per-minibatch advantage standardisation
  + value clip     PPO's clipped value loss, vf_coef 0.5
  + global clip    one global grad-norm clip, lr annealed to 0 (= every PPO technique)
  + softmax PoO    learned softmax policy over options (PPOC) instead of epsilon-greedy
  PPO              algo: ppo (configs/ppo_<env>.yaml): the one-option agent, every technique

Rows whose differences are traced hyper-parameters (lr, lambda and the technique switches) share one
compiled program, vmapped over (row x seed); the softmax row and PPO are one program each. The
one-step rows run as `advantage: gae` with gae_lambda = 0, which is exactly the one-step Q_U
(tests/test_algorithms.py).

    python -m experiments.studies.ablation --env walker2d --steps 1000000 --seeds 5 --num-envs 256 --out DIR
    python -m experiments.studies.ablation --small --out /tmp/abl          # CPU smoke size

Writes DIR/ablation.json (per-update and 5000-step-binned curves, per-seed final returns, mean and
IQM with 95% bootstrap CIs from oc_jax.report.stats), DIR/ablation.md (table) and DIR/ablation.png (curves),
after each program (partial results survive a time limit). `--redraw` redoes the table and plot.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.core.config import HParams, load
from oc_jax.core.train import make_train, seed_keys
from oc_jax.report import stats
from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]

LADDER = [  # (label, overrides), cumulative
    ("paper OC", dict(lr=1e-4, gae_lambda=0.0)),
    ("+ lr 3e-4", dict(lr=3e-4)),
    ("+ GAE(0.95)", dict(gae_lambda=0.95)),
    ("+ obs norm", dict(normalize_obs=True)),
    ("+ reward norm", dict(normalize_reward=True)),
    ("+ adv norm", dict(normalize_advantage=True)),
    ("+ value clip", dict(clip_value_loss=True, vf_coef=0.5)),
    ("+ global clip, anneal", dict(global_grad_clip=True, anneal_lr=True)),
]
OC_BASE = dict(algo="oc", num_options=2, option_policy="epsilon_greedy", advantage="gae",
               epsilon=0.15, eta=0.01, deliberation_cost=0.0, ent_coef=0.0, vf_coef=1.0,
               normalize_obs=False, normalize_reward=False, normalize_advantage=False,
               clip_value_loss=False, global_grad_clip=False, anneal_lr=False)


def ladder_configs(ppo_cfg):
    rows, kw = [], dict(OC_BASE)
    for label, over in LADDER:
        kw = {**kw, **over}
        rows.append((label, ppo_cfg.replace(**kw)))
    return rows


def compile_program(label_cfgs, seeds: int, seed0: int):
    """One compiled program for rows that differ only in traced hyper-parameters -> (run, secs)."""
    cfg0 = label_cfgs[0][1]
    tr = make_train(cfg0)
    hps = [c.hparams() for _, c in label_cfgs]
    hp = jax.tree.map(lambda *x: jnp.repeat(jnp.stack(x), seeds, axis=0), *hps)  # [R*S]
    keys = jnp.tile(seed_keys(seed0, seeds), (len(label_cfgs), 1))
    fn = jax.jit(jax.vmap(lambda k, h: tr.train(k, h)[1]["episode_return"]))
    t0 = time.perf_counter()
    compiled = fn.lower(keys, hp).compile()
    return (lambda: compiled(keys, hp)), time.perf_counter() - t0


def run_program(label_cfgs, seeds: int, run):
    cfg0 = label_cfgs[0][1]
    t0 = time.perf_counter()
    curves = np.asarray(jax.block_until_ready(run()))  # [R*S, iters]
    run_s = time.perf_counter() - t0
    steps = len(label_cfgs) * seeds * cfg0.num_iterations * cfg0.horizon
    return curves.reshape(len(label_cfgs), seeds, -1), run_s, steps / run_s


def _check_same_program(rows):
    """Rows of one program may differ only in traced fields."""
    from oc_jax.core.config import FIELD_KINDS, to_dict

    d0 = to_dict(rows[0][1])
    for _, c in rows[1:]:
        for k, v in to_dict(c).items():
            if FIELD_KINDS[k] == "static" and v != d0[k]:
                raise AssertionError(f"ablation rows differ in static field {k}")
    assert all(isinstance(getattr(rows[0][1].hparams(), f), jax.Array) for f in HParams.__annotations__)


def row_stats(curves: np.ndarray, horizon: int, total: int) -> dict:
    """Per-update returns [S, iters] -> 5000-step binned curves and the final-return summary
    (oc_jax.report.stats: each seed's mean binned return over the last 10 % of training; mean and IQM
    with 95 % bootstrap CIs over seeds), as in experiments/paper/figures.py."""
    steps = np.arange(1, curves.shape[1] + 1) * horizon
    binned = np.stack([stats.bin_curve(steps, c, None, total)[1] for c in curves])
    finals = stats.final_returns(binned)
    return {"final": finals.tolist(), **stats.summarize(finals), "binned": binned.tolist()}


def write(out: Path, results: dict) -> None:
    folders.write_text(out / "ablation.json", json.dumps(results, indent=1))
    n = results["seeds"]
    lines = [f"| row | final return: mean [95% CI] | IQM [95% CI] | per seed ({n} seeds) |",
             "|---|---|---|---|"]
    for r in results["rows"]:
        lines.append(f"| {r['label']} | {r['mean']:.0f} [{r['mean_lo']:.0f}, {r['mean_hi']:.0f}] | "
                     f"{r['iqm']:.0f} [{r['iqm_lo']:.0f}, {r['iqm_hi']:.0f}] | "
                     + ", ".join(f"{x:.0f}" for x in r["final"]) + " |")
    meta = (f"\n{results['env']} (MJX), {results['steps_per_seed']:,} steps per seed, "
            f"{results['num_envs']} envs x rollout {results['rollout']} per seed; final return = each "
            f"seed's mean 5000-step-binned return over the last 10% of training; device "
            f"{results['device']}; jax {results['jax']}.\n")
    folders.write_text(out / "ablation.md", "\n".join(lines) + meta + "\n" + "\n".join(
        f"- program `{p['rows'][0]}`..: {len(p['rows'])} rows x {n} seeds, compile "
        f"{p['compile_s']:.0f} s (programs compiled in parallel threads), run {p['run_s']:.0f} s "
        f"({p['sps']:,.0f} env steps/s)" for p in results["programs"]) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5), sharey=True)
    total = results["steps_per_seed"]
    for r in results["rows"]:
        b = np.asarray(r["binned"], dtype=float)
        x = np.minimum(stats.BIN_STEPS * np.arange(1, b.shape[1] + 1), total)
        m, lo, hi = stats.mean_ci(b)
        bold = r["label"] in ("PPO", "paper OC")
        for ax, keep in zip(axes, (True, bold or r["label"] in ("+ global clip, anneal",
                                                                 "+ softmax PoO"))):
            if keep:
                (ln,) = ax.plot(x, m, label=r["label"], lw=2.2 if bold else 1.2)
                ax.fill_between(x, lo, hi, color=ln.get_color(), alpha=0.15 if ax is axes[1] else 0.0)
    axes[0].set_title("every row (mean over seeds)")
    axes[1].set_title("paper OC, best option configs, PPO (mean, 95% bootstrap CI)")
    for ax in axes:
        ax.set_xlabel("env steps (per seed)")
        ax.legend(fontsize=8)
    axes[0].set_ylabel(f"episode return, {stats.BIN_STEPS}-step bins")
    fig.suptitle(f"{results['env']} (MJX): paper option-critic -> PPO, one technique at a time "
                 f"({n} seeds, {results['device']})")
    fig.tight_layout()
    folders.save_figure(fig, out / "ablation.png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker2d")
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--num-envs", type=int, default=256, help="envs per seed (horizon stays 2048)")
    ap.add_argument("--small", action="store_true", help="CPU smoke size: pendulum, 2 seeds, 20k")
    ap.add_argument("--only", nargs="+", choices=("ppo", "ladder", "softmax"),
                    default=("ppo", "ladder", "softmax"), help="programs to run (results merge)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--redraw", action="store_true",
                    help="recompute the table and plot from OUT/ablation.json (no training)")
    a = ap.parse_args()
    if a.redraw:
        res = json.loads((Path(a.out) / "ablation.json").read_text())
        for r in res["rows"]:
            r.update(row_stats(np.asarray(r["curves"], dtype=float), res["horizon"],
                               res["steps_per_seed"]))
        write(Path(a.out), res)
        print((Path(a.out) / "ablation.md").read_text())
        return
    if a.small:
        a.env, a.steps, a.seeds, a.num_envs = "inverted_pendulum", 20480, 2, 8
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ppo_cfg = load(ROOT / "configs" / f"ppo_{a.env}.yaml",
                   {"total_steps": a.steps, "num_envs": a.num_envs})
    ladder = ladder_configs(ppo_cfg)
    _check_same_program(ladder)
    softmax = [("+ softmax PoO", ladder[-1][1].replace(option_policy="softmax"))]
    programs = [p for name, p in (("ppo", [("PPO", ppo_cfg)]), ("ladder", ladder),
                                  ("softmax", softmax)) if name in a.only]
    results = {"env": a.env, "steps_per_seed": ppo_cfg.num_iterations * ppo_cfg.horizon,
               "seeds": a.seeds, "num_envs": a.num_envs, "rollout": ppo_cfg.rollout_length,
               "horizon": ppo_cfg.horizon, "device": str(jax.devices()[0].device_kind),
               "jax": jax.__version__, "rows": [], "programs": []}
    if (out / "ablation.json").exists():  # merge with rows run earlier (other programs)
        old = json.loads((out / "ablation.json").read_text())
        if {k: old[k] for k in ("env", "steps_per_seed", "seeds", "num_envs")} == {
                k: results[k] for k in ("env", "steps_per_seed", "seeds", "num_envs")}:
            ran = {r[0] for p in programs for r in p}
            results["rows"] = [r for r in old["rows"] if r["label"] not in ran]
            results["programs"] = [p for p in old["programs"] if p["rows"][0] not in ran]
    # compile every program first, in parallel threads (XLA compiles off the GIL), then run each
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(len(programs)) as pool:
        builds = list(pool.map(lambda rows: compile_program(rows, a.seeds, a.seed), programs))
    for rows, (run, compile_s) in zip(programs, builds):
        curves, run_s, sps = run_program(rows, a.seeds, run)
        for (label, _), c in zip(rows, curves):
            results["rows"].append({"label": label, **row_stats(c, ppo_cfg.horizon,
                                                                 results["steps_per_seed"]),
                                    "curves": np.where(np.isfinite(c), c, None).tolist()})
        results["programs"].append({"rows": [r[0] for r in rows], "compile_s": compile_s,
                                    "run_s": run_s, "sps": sps})
        print(f"[ablation] {rows[0][0]}..: compile {compile_s:.0f}s run {run_s:.0f}s "
              f"({sps:,.0f} steps/s)", flush=True)
        order = ["PPO"] + [r[0] for r in ladder] + ["+ softmax PoO"]
        results["rows"].sort(key=lambda r: order.index(r["label"]))
        write(out, results)
    print((out / "ablation.md").read_text())


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "ablation"))
