"""experiments/paper/small_seeds.py: the small runs' finals, and how often k seeds keep the ordering."""

import csv

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.paper import small_seeds


def test_small_finals_average_the_bins_of_the_last_tenth_of_the_small_run():
    rows = [{"curve": "1 option", "seed": "0", "env_steps": str(x), "return": str(r)}
            for x, r in [(85_000, 1.0), (90_000, 2.0), (95_000, 4.0), (100_000, 6.0), (105_000, 99.0)]]
    assert small_seeds.small_finals(rows, 100_000) == {"1 option": {0: 5.0}}  # bins in (90k, 100k]


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 4), st.integers(3, 12), st.integers(0, 2**31 - 1))
def test_curves_far_apart_keep_their_order_for_any_seed_count(n_curves, n_seeds, seed):
    rng = np.random.default_rng(seed)
    finals = {f"{c} options": {s: 1000.0 * c + rng.normal() for s in range(n_seeds)}
              for c in range(n_curves)}
    order, agree = small_seeds.order_agreement(finals, [1, 2, n_seeds], draws=50, seed=seed)
    assert order == [f"{c} options" for c in reversed(range(n_curves))]
    assert all(v == 1.0 for v in agree.values())


def test_curves_of_one_distribution_agree_about_as_often_as_chance():
    rng = np.random.default_rng(0)
    finals = {c: {s: float(rng.normal()) for s in range(16)} for c in ("a", "b", "c")}
    _, agree = small_seeds.order_agreement(finals, [2], draws=3000)
    assert 0.08 < agree[2] < 0.5  # 3 curves: 1/6 by chance, more for the data's own ordering


def test_main_writes_the_table_for_a_seeds_csv(tmp_path, capsys):
    src = tmp_path / "figure1_seeds.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "curve", "seed", "env_steps", "return"])
        for c, base in (("1 option", 100.0), ("2 options", 50.0)):
            for s in range(4):
                w.writerow(["walker2d", c, s, 100_000, base + s])
    assert small_seeds.main(["--seeds-csv", str(src), "--steps", "walker2d=100000", "--ks", "2",
                             "--draws", "20", "--out", str(tmp_path / "o")]) == 0
    assert "| walker2d | 100000 | 4 | 1 option > 2 options | 1.00 |" in capsys.readouterr().out
