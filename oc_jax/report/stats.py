"""Curve statistics for figures and sweeps: 5000-step binning, bootstrap bands, IQM tables.

A run logs one metrics row per update: `env_steps` (the env steps of this seed at the end of the
update's rollout), `episode_return` (mean return of the episodes that ended in that rollout, NaN if
none) and `episodes` (how many ended). The paper's Figure 1 smooths reward "by averaging over bins
of 5000 steps"; `bin_curve` does that episode-weighted: bin b covers env steps (b*w, (b+1)*w] and
holds the mean return of every episode that ended in rows whose `env_steps` falls in it. Bins with
no finished episode carry the previous bin's value forward (NaN before the first episode).

Across seeds, `mean_ci` gives the mean and a 95 % percentile bootstrap interval per bin
(`scipy.stats.bootstrap`, vectorised over bins), and `summarize` gives the final-return table:
mean and IQM (the 25 %-trimmed mean, `scipy.stats.trim_mean`, as rliable defines it), each with a
bootstrap CI over seeds. For one task, rliable's stratified bootstrap is this plain bootstrap over
runs, so scipy (already required by jax) is used rather than a new dependency.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np
from scipy import stats as sps

BIN_STEPS = 5000  # the paper's smoothing window (Figure 1)
N_RESAMPLES = 2000


def _ret(r: dict[str, Any]) -> float:
    v = r.get("episode_return")
    return np.nan if v is None else float(v)


def bin_curve(env_steps: np.ndarray, returns: np.ndarray, episodes: np.ndarray | None,
              total_steps: int, bin_steps: int = BIN_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """One seed's rows -> (bin right edges [B], binned episode return [B]).

    env_steps, returns, episodes: [rows] (episodes: episodes that ended in each row; None = 1 each).
    B = ceil(total_steps / bin_steps); the last edge is total_steps. Each row goes to the bin holding
    its `env_steps`; a bin's value is the episode-weighted mean of its rows' returns; empty bins carry
    the last value forward.
    """
    n_bins = -(-int(total_steps) // bin_steps)
    edges = np.minimum(bin_steps * np.arange(1, n_bins + 1, dtype=np.int64), int(total_steps))
    x = np.asarray(env_steps, dtype=np.int64)
    y = np.asarray(returns, dtype=float)
    w = np.ones_like(y) if episodes is None else np.asarray(episodes, dtype=float)
    ok = np.isfinite(y) & (w > 0) & (x >= 1) & (x <= n_bins * bin_steps)
    idx = (x[ok] - 1) // bin_steps
    num = np.bincount(idx, weights=y[ok] * w[ok], minlength=n_bins)
    den = np.bincount(idx, weights=w[ok], minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        vals = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    for i in range(1, n_bins):  # forward fill
        if not np.isfinite(vals[i]):
            vals[i] = vals[i - 1]
    return edges, vals


def binned_seeds(rows: list[dict[str, Any]], total_steps: int,
                 bin_steps: int = BIN_STEPS) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """metrics.jsonl rows (any number of seeds) -> (bin edges [B], {seed: binned return [B]})."""
    out: dict[int, np.ndarray] = {}
    edges = None
    for seed in sorted({r["seed"] for r in rows}):
        rs = [r for r in rows if r["seed"] == seed]
        eps = np.array([r.get("episodes", 1) if r.get("episodes") is not None else 0 for r in rs],
                       dtype=float)
        edges, out[seed] = bin_curve(np.array([r["env_steps"] for r in rs]),
                                     np.array([_ret(r) for r in rs]), eps, total_steps, bin_steps)
    if edges is None:
        edges = np.minimum(bin_steps * np.arange(1, -(-int(total_steps) // bin_steps) + 1), total_steps)
    return edges, out


def bootstrap_ci(samples: np.ndarray, statistic=np.mean, confidence: float = 0.95,
                 n_resamples: int = N_RESAMPLES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap CI of `statistic` over axis 0 of samples [n, ...] -> (low, high) [...].

    Columns with a non-finite sample, or fewer than 2 samples, get NaN (no honest interval).
    """
    y = np.asarray(samples, dtype=float)
    shape = y.shape[1:]
    lo, hi = np.full(shape, np.nan), np.full(shape, np.nan)
    if y.shape[0] < 2:
        return lo, hi
    cols = np.all(np.isfinite(y), axis=0)
    if not cols.any():
        return lo, hi
    sub = y[:, cols]
    spread = np.ptp(sub, axis=0) > 0
    res_lo, res_hi = sub[0].copy(), sub[0].copy()  # all seeds equal -> the interval is that value
    if spread.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = sps.bootstrap((sub[:, spread],), statistic, axis=0, vectorized=True,
                                n_resamples=n_resamples, confidence_level=confidence,
                                method="percentile", rng=np.random.default_rng(seed))
        res_lo[spread], res_hi[spread] = res.confidence_interval.low, res.confidence_interval.high
    lo[cols], hi[cols] = res_lo, res_hi
    return lo, hi


def mean_ci(curves: np.ndarray, confidence: float = 0.95, n_resamples: int = N_RESAMPLES,
            seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """curves [seeds, bins] -> (mean, CI low, CI high) [bins]; NaN where a seed has no value yet."""
    y = np.asarray(curves, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.where(np.all(np.isfinite(y), axis=0), y.mean(axis=0), np.nan)
    lo, hi = bootstrap_ci(y, np.mean, confidence, n_resamples, seed)
    return mean, lo, hi


def iqm(x: np.ndarray, axis: int | None = 0) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % (rliable's IQM)."""
    return sps.trim_mean(x, 0.25, axis=axis)


def final_returns(curves: np.ndarray, fraction: float = 0.1) -> np.ndarray:
    """curves [seeds, bins] -> each seed's mean binned return over the last `fraction` of training."""
    y = np.asarray(curves, dtype=float)
    k = max(1, int(round(fraction * y.shape[1])))
    return y[:, -k:].mean(axis=1)


def summarize(finals: Iterable[float], confidence: float = 0.95, n_resamples: int = N_RESAMPLES,
              seed: int = 0) -> dict[str, float]:
    """Per-seed final returns -> n, mean, IQM and their bootstrap CIs (NaN CI for n < 2)."""
    x = np.asarray(list(finals), dtype=float)
    x = x[np.isfinite(x)]
    out: dict[str, float] = {"n": int(len(x))}
    for name, fn in (("mean", np.mean), ("iqm", lambda a, axis=0: iqm(a, axis=axis))):
        out[name] = float(fn(x, axis=0)) if len(x) else float("nan")
        lo, hi = bootstrap_ci(x[:, None], fn, confidence, n_resamples, seed)
        out[f"{name}_lo"], out[f"{name}_hi"] = float(lo[0]), float(hi[0])
    return out


class CurveStats(NamedTuple):
    """Binned curves of one labelled group of seeds and their across-seed statistics."""

    edges: np.ndarray  # [B] bin right edges (env steps per seed)
    seeds: list[int]
    per_seed: np.ndarray  # [S, B] binned return
    mean: np.ndarray  # [B]
    lo: np.ndarray  # [B] 95 % bootstrap CI of the mean
    hi: np.ndarray


def curve_stats(rows: list[dict[str, Any]], total_steps: int | None = None,
                bin_steps: int = BIN_STEPS, seed: int = 0) -> CurveStats:
    """metrics rows of one group (several seeds) -> CurveStats (total_steps: the largest env_steps)."""
    if total_steps is None:
        total_steps = max((int(r["env_steps"]) for r in rows), default=bin_steps)
    edges, by_seed = binned_seeds(rows, total_steps, bin_steps)
    seeds = sorted(by_seed)
    y = np.stack([by_seed[s] for s in seeds]) if seeds else np.zeros((0, len(edges)))
    mean, lo, hi = mean_ci(y, seed=seed) if seeds else (np.full(len(edges), np.nan),) * 3
    return CurveStats(edges, seeds, y, mean, lo, hi)
