"""experiments/studies/ablation.py: the ladder is one compiled program (traced differences only), cumulative,
and its statistics come from oc_jax.report.stats."""

from pathlib import Path

import numpy as np

from experiments.studies import ablation as ablation
from oc_jax.core.config import FIELD_KINDS, load, to_dict

ROOT = Path(__file__).resolve().parents[1]


def test_ladder_rows_share_one_program_and_add_one_technique_each():
    ppo = load(ROOT / "configs" / "ppo_walker2d.yaml")
    rows = ablation.ladder_configs(ppo)
    ablation._check_same_program(rows)  # raises if a static field differs
    first = rows[0][1]
    assert (first.algo, first.num_options, first.gae_lambda, first.lr) == ("oc", 2, 0.0, 1e-4)
    assert not any(getattr(first, k) for k in ("normalize_obs", "normalize_reward", "global_grad_clip"))
    last = rows[-1][1]
    for k in ("normalize_obs", "normalize_reward", "normalize_advantage", "clip_value_loss",
              "global_grad_clip", "anneal_lr"):
        assert getattr(last, k) == getattr(ppo, k) is True  # the top of the ladder has every technique
    for (_, a), (_, b) in zip(rows, rows[1:]):
        changed = {k for k, v in to_dict(b).items() if to_dict(a)[k] != v}
        assert changed and all(FIELD_KINDS[k] == "traced" for k in changed)


def test_row_stats_bins_and_summarises():
    curves = np.tile(np.linspace(0, 100, 50), (3, 1)) + np.arange(3)[:, None]
    r = ablation.row_stats(curves, horizon=2000, total=100_000)
    assert len(r["binned"][0]) == 20 and r["n"] == 3
    np.testing.assert_allclose(r["mean"], np.mean(r["final"]))
    assert r["mean_lo"] <= r["mean"] <= r["mean_hi"]
