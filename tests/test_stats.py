"""Binning, bootstrap bands and IQM (oc_jax/report/stats.py) against plain numpy references."""

import numpy as np
import pytest

from oc_jax.report import stats


def _ref_bin(x, y, n, total, w):
    """Loop reference: bin b = (b*w, (b+1)*w], episode-weighted mean, forward-filled."""
    nb = -(-total // w)
    out = np.full(nb, np.nan)
    for b in range(nb):
        sel = [(yi, ni) for xi, yi, ni in zip(x, y, n) if b * w < xi <= (b + 1) * w
               and np.isfinite(yi) and ni > 0]
        if sel:
            out[b] = sum(yi * ni for yi, ni in sel) / sum(ni for _, ni in sel)
        elif b > 0:
            out[b] = out[b - 1]
    return out


@pytest.mark.parametrize("horizon", [1000, 2048, 5000, 16384])
def test_bin_curve_matches_loop_reference(horizon):
    rng = np.random.default_rng(horizon)
    total = 200_000
    x = np.arange(1, total // horizon + 1) * horizon
    y = rng.normal(100, 30, len(x))
    n = rng.integers(0, 4, len(x)).astype(float)  # some rows end no episode
    y[rng.random(len(x)) < 0.1] = np.nan  # and some log NaN
    edges, got = stats.bin_curve(x, y, n, total)
    np.testing.assert_array_equal(edges, 5000 * np.arange(1, 41))
    np.testing.assert_allclose(got, _ref_bin(x, y, n, total, 5000), equal_nan=True)


def test_last_bin_ends_at_the_budget():
    edges, y = stats.bin_curve(np.array([2048, 4096, 6144]), np.array([1.0, 2.0, 3.0]), None, 6144)
    np.testing.assert_array_equal(edges, [5000, 6144])
    np.testing.assert_allclose(y, [1.5, 3.0])


def test_binned_seeds_splits_rows_by_seed_and_weights_by_episodes():
    rows = [{"seed": 0, "env_steps": 2500, "episode_return": 10.0, "episodes": 3},
            {"seed": 0, "env_steps": 5000, "episode_return": 20.0, "episodes": 1},
            {"seed": 0, "env_steps": 7500, "episode_return": None, "episodes": 0},
            {"seed": 1, "env_steps": 5000, "episode_return": None, "episodes": 0},
            {"seed": 1, "env_steps": 10000, "episode_return": 4.0, "episodes": 2}]
    edges, by_seed = stats.binned_seeds(rows, 10000)
    np.testing.assert_array_equal(edges, [5000, 10000])
    np.testing.assert_allclose(by_seed[0], [12.5, 12.5])  # (3*10 + 20) / 4, then carried forward
    np.testing.assert_allclose(by_seed[1], [np.nan, 4.0])  # NaN before the first episode


def _ref_bootstrap(y, n_boot, rng, stat=np.mean):
    idx = rng.integers(0, y.shape[0], (n_boot, y.shape[0]))
    boots = np.stack([stat(y[i], axis=0) for i in idx])
    return np.percentile(boots, 2.5, axis=0), np.percentile(boots, 97.5, axis=0)


def test_mean_ci_matches_numpy_bootstrap_and_covers_the_true_mean():
    rng = np.random.default_rng(0)
    mu = np.linspace(0, 1000, 300)  # 300 bins = 300 independent trials of a 16-seed experiment
    curves = mu + rng.normal(0, 50, (16, 300))
    mean, lo, hi = stats.mean_ci(curves)
    np.testing.assert_allclose(mean, curves.mean(0))
    ref_lo, ref_hi = _ref_bootstrap(curves, 4000, np.random.default_rng(1))
    width = ref_hi - ref_lo
    np.testing.assert_allclose(lo, ref_lo, atol=0.15 * width.mean())
    np.testing.assert_allclose(hi, ref_hi, atol=0.15 * width.mean())
    np.testing.assert_allclose((hi - lo).mean(), 2 * 1.96 * 50 / 4, rtol=0.12)  # ~ normal theory
    coverage = np.mean((lo <= mu) & (mu <= hi))
    assert 0.86 <= coverage <= 0.99, coverage  # percentile bootstrap slightly under-covers at n=16


def test_bootstrap_ci_edge_cases():
    y = np.array([[1.0, 5.0, np.nan], [1.0, 7.0, 2.0]])
    lo, hi = stats.bootstrap_ci(y)
    assert lo[0] == hi[0] == 1.0  # all seeds equal: the interval is that value
    assert 5.0 <= lo[1] < hi[1] <= 7.0
    assert np.isnan(lo[2]) and np.isnan(hi[2])  # a seed without data: no interval
    lo, hi = stats.bootstrap_ci(np.ones((1, 3)))
    assert np.isnan(lo).all()  # one seed: no interval


@pytest.mark.parametrize("n", [4, 10, 16, 17])
def test_iqm_is_the_mean_of_the_middle_half(n):
    x = np.random.default_rng(n).exponential(100, n)
    k = int(0.25 * n)
    np.testing.assert_allclose(stats.iqm(x), np.sort(x)[k:n - k].mean())


def test_summarize_gives_mean_iqm_and_intervals():
    x = np.random.default_rng(3).normal(500, 100, 32)
    x[0] = 1e6  # one outlier moves the mean, hardly the IQM
    s = stats.summarize(x)
    assert s["n"] == 32
    np.testing.assert_allclose(s["mean"], x.mean())
    np.testing.assert_allclose(s["iqm"], np.sort(x)[8:24].mean())
    assert s["mean_lo"] <= s["mean"] <= s["mean_hi"] and s["iqm_lo"] <= s["iqm"] <= s["iqm_hi"]
    assert abs(s["iqm"] - 500) < 60 < abs(s["mean"] - 500)
    one = stats.summarize([7.0])
    assert one["mean"] == 7.0 and np.isnan(one["mean_lo"])


def test_final_returns_averages_the_last_tenth():
    curves = np.arange(40, dtype=float).reshape(2, 20)
    np.testing.assert_allclose(stats.final_returns(curves), [18.5, 38.5])
