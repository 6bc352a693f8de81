"""Plots of what the options do (matplotlib, Agg backend; files only, no windows).

`plot_options(run_dir, eval_dir, episode)` writes into `RUN_DIR/plots/` (regenerated from the data
each time; the data files are never touched):

* ``option_timeline.png``   -- one evaluation episode: the active option at each step (coloured
                               band), beta_{w_t}(s_{t+1}) and the reward; for MJX envs also state
                               quantities of s_t coloured by the active option (Walker2d: torso
                               height and forward velocity; InvertedPendulum: pole angle, cart);
* ``option_usage.png``      -- over training (metrics.jsonl), for the evaluated agent's seed:
                               usage share per option, termination probability by option and
                               switch rate, option durations (updates flagged as collapsed are
                               shaded); and each seed's share of its most used option;
* ``option_durations.png``  -- histograms of option durations per option (fixed power-of-two
                               bins): the last 20 % of training updates, and the evaluation;
* ``option_diagnostics.png`` -- with config `diagnostics` on (the ``diag/*`` metrics): per seed,
                               options ranked by their share of the samples (rank 0: the most used),
                               then averaged over seeds: that share, each rank's mean |advantage|
                               and termination advantage, beta by value region over the last 20 %
                               of updates, the non-greedy re-choice rate and the Q_Omega gap.

Reward curves: `plot_curve` draws one run's seeds (the run folder's ``reward_curve.png``);
`plot_curves` / `draw_curves` draw labelled groups of runs as 5000-step binned means with a 95 %
bootstrap band (`oc-jax plot`, sweeps' ``curves.png``, the paper figures).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from oc_jax.core.analysis import COLLAPSE_USAGE, duration_bin_labels, option_segments
from oc_jax.envs.registry import render_spec
from oc_jax.report.agent import EvalError
from oc_jax.report.eval_files import check_episode, evaluation_episodes, read_trace
from oc_jax.run import folders
from oc_jax.run.folders import OUTPUT_TAG, PLOT_DIR, open_folder
from oc_jax.run.metrics import forward_fill, has_metrics, read_metrics
from oc_jax.run.preflight import check_new_dir, check_run_dir


def _plt():
    import matplotlib  # start-up: matplotlib loads at the first plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up: matplotlib

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write `fig` atomically (temporary sibling, then rename) with `folders.OUTPUT_TAG` in its
    metadata, so a later `--overwrite` knows the file is oc-jax's; closes nothing."""
    path = Path(path)
    key = {".png": "Software", ".pdf": "Creator", ".svg": "Creator"}.get(path.suffix.lower())
    folders.save_figure(fig, path, dpi=dpi, **({"metadata": {key: OUTPUT_TAG}} if key else {}))
    return path


def option_colors(n: int) -> list:
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def _episode(trace: dict[str, np.ndarray], episode: int) -> dict[str, np.ndarray]:
    sel = trace["episode"] == episode
    if not sel.any():
        raise ValueError(f"--episode {episode}: the evaluation has episodes 0.."
                         f"{int(trace['episode'].max())}")
    ep = {k: v[sel] for k, v in trace.items()}
    order = np.argsort(ep["step"])
    return {k: v[order] for k, v in ep.items()}


def _coloured_line(ax, x: np.ndarray, y: np.ndarray, option: np.ndarray, colors: list) -> None:
    from matplotlib.collections import LineCollection  # start-up: matplotlib

    pts = np.stack([x, y], axis=1)
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    ax.add_collection(LineCollection(segs, colors=[colors[o] for o in option[:-1]], lw=1.5))
    ax.set_xlim(x.min(), max(x.max(), x.min() + 1))
    lo, hi = float(np.min(y)), float(np.max(y))
    pad = 0.05 * (hi - lo) if hi > lo else 0.5
    ax.set_ylim(lo - pad, hi + pad)


def plot_timeline(trace: dict[str, np.ndarray], episode: int, num_options: int, env: str,
                  path: Path, title: str = "") -> Path:
    """Active option (band), beta and reward over one episode; state quantities coloured by option."""
    plt = _plt()
    from matplotlib.patches import Patch  # start-up: matplotlib

    ep = _episode(trace, episode)
    t, opt = ep["step"], ep["option"]
    colors = option_colors(num_options)
    states = [k for k in render_spec(env).panels if k in ep]  # the env's (trace.csv columns)
    fig, axes = plt.subplots(2 + len(states), 1, figsize=(9, 2.2 * (2 + len(states))), sharex=True,
                             gridspec_kw={"height_ratios": [0.6, 1.2] + [1.2] * len(states)})
    ax = axes[0]
    for a, b, o in option_segments(opt):
        ax.axvspan(t[a] - 0.5, t[b - 1] + 0.5, color=colors[o], lw=0)
    term = t[ep["option_terminated"] == 1]
    ax.vlines(term, 0, 1, color="k", lw=0.6, alpha=0.6)
    ax.set_yticks([])
    ax.set_ylabel("option")
    ax.legend(handles=[Patch(color=colors[o], label=f"option {o}") for o in range(num_options)]
              + ([plt.Line2D([], [], color="k", lw=0.6, label="termination")] if term.size else []),
              loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    ax.set_title(title or f"{env}: evaluation episode {episode}, {len(t)} steps, return "
                 f"{ep['reward'].sum():.1f}")
    ax = axes[1]
    _coloured_line(ax, t.astype(float), ep["beta"], opt, colors)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel(r"$\beta_{\omega_t}(s_{t+1})$")
    ax2 = ax.twinx()
    ax2.plot(t, ep["reward"], color="0.5", lw=0.7, alpha=0.7)
    ax2.set_ylabel("reward", color="0.5")
    for ax, k in zip(axes[2:], states):
        _coloured_line(ax, t.astype(float), ep[k], opt, colors)
        ax.set_ylabel(k.replace("_", " "))
    for ax in axes:
        ax.grid(alpha=0.25)
    axes[-1].set_xlabel("step")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _series(rows: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(env_steps [U], values [seeds, U, ...]) of a logged key, NaN for None; None if not logged."""
    if not rows or key not in rows[0]:
        return None
    seeds = sorted({r["seed"] for r in rows})
    per = [[r for r in rows if r["seed"] == s] for s in seeds]
    u = min(len(p) for p in per)
    x = np.array([r["env_steps"] for r in per[0][:u]], float)
    vals = np.array([[np.array(r[key], dtype=float) for r in p[:u]] for p in per], dtype=float)
    return x, vals


def _nanmean(a: np.ndarray, axis: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(a, axis=axis)


def _log_axis(ax) -> None:
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter  # start-up: matplotlib

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())


def plot_usage(rows: list[dict[str, Any]], num_options: int, path: Path, title: str = "",
               seed: int | None = None) -> Path:
    """Over training, for one seed (option labels are arbitrary per seed, so they are not averaged):
    usage share per option, beta by option and switch rate, option durations (collapsed updates
    shaded); and for every seed the share of its most used option (collapse above 0.95)."""

    plt = _plt()
    colors = option_colors(num_options)
    usage = _series(rows, "option_usage")
    if usage is None:
        raise ValueError("metrics.jsonl has no 'option_usage'")
    seeds = sorted({r["seed"] for r in rows})
    seed = seeds[0] if seed is None or seed not in seeds else seed
    i = seeds.index(seed)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9.5), sharex=True)
    x, u = usage
    axes[0].stackplot(x, np.nan_to_num(u[i]).T, colors=colors,
                      labels=[f"option {o}" for o in range(num_options)])
    axes[0].set_ylim(0, 1)
    axes[0].set_ylabel(f"usage share\n(seed {seed})")
    axes[0].set_title(title)
    beta = _series(rows, "option_beta")
    if beta is not None:
        for o in range(num_options):
            axes[1].plot(x, beta[1][i, :, o], color=colors[o], lw=1.2, label=rf"$\beta$ option {o}")
    sw = _series(rows, "switch_rate")
    if sw is not None:
        axes[1].plot(x, sw[1][i], color="k", lw=1, ls="--", label="switch rate")
    axes[1].set_ylabel(f"termination prob.\n/ switch rate (seed {seed})")
    axes[1].set_ylim(-0.02, 1.02)
    dur = _series(rows, "option_duration")
    if dur is not None:
        axes[2].plot(x, dur[1][i], color="k", lw=1.2, label="mean (all options)")
    dbo = _series(rows, "option_duration_by_option")
    if dbo is not None:
        for o in range(num_options):
            axes[2].plot(x, dbo[1][i, :, o], color=colors[o], lw=0.9, alpha=0.8, label=f"option {o}")
    col = _series(rows, "option_collapse")
    if col is not None:
        step = x[1] - x[0] if len(x) > 1 else 1.0
        for j in np.flatnonzero(np.nan_to_num(col[1][i]).astype(bool)):  # 0 / 1 per update
            axes[2].axvspan(x[j] - step, x[j], color="red", alpha=0.12, lw=0)
        axes[2].plot([], [], color="red", alpha=0.3, lw=6, label="collapsed")
    _log_axis(axes[2])
    axes[2].set_ylabel(f"option duration\n(steps, seed {seed})")
    dom = np.nanmax(u, axis=-1)  # [seeds, U]
    for j, s in enumerate(seeds):
        axes[3].plot(x, dom[j], lw=1.0, alpha=0.8, label=f"seed {s}" if len(seeds) <= 8 else None)
    axes[3].axhline(COLLAPSE_USAGE, color="red", lw=0.8, ls=":", label=f"collapse ({COLLAPSE_USAGE})")
    axes[3].set_ylim(1.0 / num_options - 0.02, 1.02)
    axes[3].set_ylabel("share of the most\nused option")
    axes[3].set_xlabel("env steps (per seed)")
    for ax in axes:
        ax.grid(alpha=0.25)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_durations(rows: list[dict[str, Any]], eval_hist: np.ndarray | None, num_options: int,
                   path: Path, title: str = "", last_frac: float = 0.2) -> Path:
    """Duration histograms per option: last `last_frac` of training updates, and the evaluation."""
    plt = _plt()
    colors = option_colors(num_options)
    labels = duration_bin_labels()
    panels = []
    hist = _series(rows, "option_duration_hist")
    if hist is not None:
        x, h = hist  # [seeds, U, O, B]
        k = max(1, int(round(last_frac * h.shape[1])))
        panels.append((f"training, last {k} of {h.shape[1]} updates (all seeds)",
                       np.nansum(h[:, -k:], axis=(0, 1))))
    if eval_hist is not None:
        panels.append(("evaluation", np.asarray(eval_hist, float)))
    if not panels:
        raise ValueError("no duration histograms (metrics.jsonl has no 'option_duration_hist' and "
                         "there is no evaluation)")
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.2 * len(panels)), squeeze=False)
    width = 0.8 / num_options
    for ax, (name, hh) in zip(axes[:, 0], panels):
        total = max(hh.sum(), 1.0)
        last = int(np.max(np.flatnonzero(hh.sum(0) > 0), initial=0)) + 1
        last = max(last, 4)
        for o in range(num_options):
            ax.bar(np.arange(last) + (o - (num_options - 1) / 2) * width, hh[o, :last] / total,
                   width=width, color=colors[o], label=f"option {o} ({int(hh[o].sum())} ended)")
        ax.set_xticks(np.arange(last), labels[:last], rotation=30, fontsize=8)
        ax.set_ylabel("share of option instances")
        ax.set_title(name, fontsize=10)
        ax.legend(fontsize=8, frameon=False)
        ax.grid(alpha=0.25, axis="y")
    axes[-1, 0].set_xlabel("option duration (steps)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectory_3d(position: np.ndarray, option: np.ndarray, targets: np.ndarray | None,
                       num_options: int, path: Path, title: str = "") -> Path:
    """PyFlyt: the drone's 3-D path [T, 3] coloured by the active option, and the waypoints [K, 3]
    (numbered in the order they must be reached)."""
    plt = _plt()
    from matplotlib.patches import Patch  # start-up: matplotlib
    from mpl_toolkits.mplot3d.art3d import Line3DCollection  # start-up: matplotlib

    colors = option_colors(num_options)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    segs = np.stack([position[:-1], position[1:]], axis=1)
    ax.add_collection3d(Line3DCollection(segs, colors=[colors[o] for o in option[:-1]], lw=2))
    ax.scatter(*position[0], color="k", marker="o", s=30, label="start")
    pts = [position]
    if targets is not None:
        targets = targets[np.all(np.isfinite(targets), axis=1)]
        if len(targets):
            ax.scatter(*targets.T, color="red", marker="*", s=120, label="waypoints")
            for i, tgt in enumerate(targets):
                ax.text(*tgt, f" {i + 1}", color="red")
            pts.append(targets)
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.5)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(max(0.0, mid[2] - half), mid[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    handles = [Patch(color=colors[o], label=f"option {o}") for o in range(num_options)]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], fontsize=8, loc="upper left")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def check_plots_folder(run_dir: str | Path) -> None:
    """RUN_DIR/plots can be written by plot-options: absent or empty, or a plots folder oc-jax wrote
    whose files are all its own and unchanged (plot-options replaces its own figures, so no
    --overwrite is asked for). Else EvalError: what is there, and that it was left as it is."""
    try:
        check_new_dir(Path(run_dir) / PLOT_DIR, overwrite=True, flag="RUN_DIR/plots",
                      what="plots folder", kinds=("plots",), error=EvalError)
    except (EvalError, folders.RunDirError) as e:
        why = str(e).removeprefix("--overwrite: ").split("; not replacing it")[0]
        raise EvalError(f"plot-options: {why}; it was left as it is: move it away to plot "
                        f"'{run_dir}' again") from None


def plot_options(run_dir: str | Path, eval_dir: str | Path | None, episode: int = 0) -> list[Path]:
    """All option plots of a run folder into RUN_DIR/plots/ -> the files written."""
    run_dir = Path(run_dir)
    check_run_dir(run_dir, error=EvalError)
    check_plots_folder(run_dir)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    out = run_dir / PLOT_DIR
    lock = open_folder(out, "plots", "plots folder", EvalError)  # marked, one writer
    try:
        return _plot_options(run_dir, out, cfg, eval_dir, episode)
    finally:
        lock.release()


def _plot_options(run_dir: Path, out: Path, cfg: dict[str, Any], eval_dir: str | Path | None,
                  episode: int) -> list[Path]:

    env, n_opt = cfg["env"], int(cfg["num_options"])
    written = []
    eval_hist, agent_seed = None, None
    if eval_dir is not None and (Path(eval_dir) / "trace.csv").is_file():
        check_episode(episode, evaluation_episodes(Path(eval_dir)))
        trace = read_trace(eval_dir)
        info = json.loads((Path(eval_dir) / "eval.json").read_text())
        eval_hist = np.array(info["option_stats"]["option_duration_hist"], float)
        mode = "deterministic" if info.get("deterministic") else "stochastic"
        agent_seed = info.get("agent_seed")
        try:
            written.append(plot_timeline(
                trace, episode, n_opt, info.get("env", env), out / "option_timeline.png",
                f"{env}, {n_opt} options: eval episode {episode} ({mode}), return "
                f"{info['returns'][episode]:.1f}" if episode < len(info["returns"]) else ""))
        except ValueError as e:
            raise EvalError(str(e)) from None
    rows = read_metrics(run_dir) if has_metrics(run_dir) else []
    title = f"{env}, {n_opt} options, {len({r['seed'] for r in rows})} seed(s)"
    if rows and "option_usage" in rows[0]:
        written.append(plot_usage(rows, n_opt, out / "option_usage.png", title, agent_seed))
    if (rows and "option_duration_hist" in rows[0]) or eval_hist is not None:
        written.append(plot_durations(rows, eval_hist, n_opt, out / "option_durations.png", title))
    if rows and "diag/adv_abs_by_option" in rows[0] and n_opt > 1:
        written.append(plot_diagnostics(rows, n_opt, out / "option_diagnostics.png", title))
    return written


def ranked_diagnostics(rows: list[dict[str, Any]], num_options: int) -> dict[str, np.ndarray]:
    """The diag/* series with each seed's options ranked by their mean share of the samples over
    the run (rank 0 = the most used; labels are arbitrary per seed, ranks are comparable):
    {"x": [U], key: [seeds, U, O(, R)] ranked}, plus "rank" [seeds, O] (the option of each rank)."""
    x, share = _series(rows, "diag/sample_share_by_option")
    share = share[..., :num_options]
    order = np.argsort(-_nanmean(share, 1), axis=-1)  # [S, O]
    out: dict[str, np.ndarray] = {"x": x, "rank": order}
    for k in ("diag/sample_share_by_option", "diag/adv_abs_by_option", "diag/adv_std_by_option",
              "diag/term_adv_by_option", "diag/beta_by_region", "diag/usage_by_region",
              "diag/q_by_option"):
        ser = _series(rows, k)
        if ser is None:
            continue
        v = ser[1][:, :, :num_options]
        idx = order[:, None, :].reshape(order.shape[0], 1, num_options, *([1] * (v.ndim - 3)))
        out[k] = np.take_along_axis(v, np.broadcast_to(idx, v.shape[:2] + (num_options,) + v.shape[3:]),
                                    axis=2)
    for k in ("diag/nongreedy_rate", "diag/q_gap"):
        ser = _series(rows, k)
        if ser is not None:
            out[k] = ser[1]
    return out


def plot_diagnostics(rows: list[dict[str, Any]], num_options: int, path: Path, title: str = "") -> Path:
    """The collapse diagnostics over training, options ranked by use per seed (`ranked_diagnostics`)."""
    plt = _plt()
    d = ranked_diagnostics(rows, num_options)
    x = d["x"]
    colors = option_colors(num_options)
    fig, axes = plt.subplots(5, 1, figsize=(8, 12))
    lab = [f"rank {o} ({'most used' if o == 0 else 'less used'})" for o in range(num_options)]
    for o in range(num_options):
        axes[0].plot(x, _nanmean(d["diag/sample_share_by_option"][:, :, o], 0), color=colors[o], label=lab[o])
        axes[1].plot(x, _nanmean(d["diag/adv_abs_by_option"][:, :, o], 0), color=colors[o], label=lab[o])
        axes[2].plot(x, _nanmean(d["diag/term_adv_by_option"][:, :, o], 0), color=colors[o], label=lab[o])
    axes[0].set_ylabel("share of samples")
    axes[0].set_ylim(0, 1)
    axes[0].set_title(title + f" (mean of {d['rank'].shape[0]} seed(s))")
    axes[1].set_ylabel("mean |advantage|")
    axes[2].axhline(0, color="k", lw=0.6)
    axes[2].set_ylabel("Q(s',w) - V(s') + eta")
    tail = slice(int(0.8 * len(x)), None)
    beta = _nanmean(_nanmean(d["diag/beta_by_region"][:, tail], 1), 0)  # [O, R]
    width = 0.8 / num_options
    for o in range(num_options):
        axes[3].bar(np.arange(beta.shape[1]) + o * width, beta[o], width, color=colors[o], label=lab[o])
    axes[3].set_xticks(np.arange(beta.shape[1]) + 0.4 - width / 2,
                       ["low V", "middle V", "high V"][:beta.shape[1]])
    axes[3].set_ylabel("beta, last 20 %")
    if "diag/nongreedy_rate" in d:
        axes[4].plot(x, _nanmean(d["diag/nongreedy_rate"], 0), color="k", label="non-greedy re-choices")
    ax2 = axes[4].twinx()
    if "diag/q_gap" in d:
        ax2.plot(x, _nanmean(d["diag/q_gap"], 0), color="tab:red", label="Q gap (right)")
    ax2.set_ylabel("Q_Omega gap", color="tab:red")
    axes[4].set_ylabel("share")
    axes[4].set_xlabel("env steps (per seed)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


# --- reward curves -------------------------------------------------------------------------------
def plot_curve(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib  # start-up: matplotlib loads at the first plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up: matplotlib

    fig, ax = plt.subplots(figsize=(6, 4))
    curves = []
    for seed in sorted({r["seed"] for r in rows}):
        rs = [r for r in rows if r["seed"] == seed]
        x = np.array([r["env_steps"] for r in rs])
        y = forward_fill(np.array([np.nan if r["episode_return"] is None else r["episode_return"]
                                   for r in rs]))
        curves.append(y)
        ax.plot(x, y, lw=0.8, alpha=0.4)
    ys = np.array(curves)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ax.plot(x, np.nanmean(ys, 0), color="k", lw=2, label=f"mean of {len(curves)} seed(s)")
    ax.set_xlabel("env steps (per seed)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def draw_curves(ax, stats: dict[str, Any], colors: dict[str, Any] | None = None) -> None:
    """Draw {label: stats.CurveStats} on `ax`: binned mean over seeds and its 95 % bootstrap band."""
    for label, cs in stats.items():
        n = len(cs.seeds)
        color = (colors or {}).get(label)
        (line,) = ax.plot(cs.edges, cs.mean, lw=1.8, color=color, label=f"{label} (n={n})")
        if n >= 2:
            ax.fill_between(cs.edges, cs.lo, cs.hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("env steps (per seed)")
    ax.set_ylabel("episode return")
    ax.grid(alpha=0.3)


def plot_curves(curves: dict[str, list[dict[str, Any]]], path: str | Path, title: str,
                total_steps: int | None = None, bin_steps: int | None = None) -> dict[str, Any]:
    """Labelled groups of metric rows (several seeds each) -> one PNG (and PDF if path ends .pdf):
    curves binned over `bin_steps` env steps (the paper's 5000), mean and 95 % bootstrap band over
    seeds. Returns {label: stats.CurveStats}."""
    import matplotlib  # start-up: matplotlib loads at the first plot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up: matplotlib

    from oc_jax.report import stats  # start-up: scipy

    bin_steps = bin_steps or stats.BIN_STEPS
    cs = {k: stats.curve_stats(v, total_steps, bin_steps) for k, v in curves.items() if v}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw_curves(ax, cs)
    ax.set_title(title, fontsize=10)
    if cs:
        ax.legend(fontsize=8)
    ax.text(0.99, 0.01, f"{bin_steps}-step bins; band: 95% bootstrap CI of the mean",
            transform=ax.transAxes, ha="right", va="bottom", fontsize=7, alpha=0.7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return cs
