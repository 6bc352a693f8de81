"""experiments/studies/option_search.py: the rule that decides whether a setting keeps its options."""

from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from experiments.studies import option_search as search

ROOT = Path(__file__).resolve().parents[1]


def _rows(seed, usage, duration, n=20, ret=1.0):
    return [{"seed": seed, "env_steps": 1000 * (i + 1), "episode_return": ret * i, "episodes": 1,
             "option_usage": usage, "option_duration": duration} for i in range(n)]


def test_keeps_options_needs_two_used_options_and_long_enough_durations():
    assert search.keeps_options(_rows(0, [0.6, 0.4], 12.0))
    assert not search.keeps_options(_rows(0, [0.95, 0.05], 12.0))  # one option takes the steps
    assert not search.keeps_options(_rows(0, [0.5, 0.5], 4.0))  # options near primitive actions
    # only the last 10 % of updates count
    early_bad = _rows(0, [1.0, 0.0], 1.0)[:18] + _rows(0, [0.5, 0.5], 9.0)[18:]
    assert search.keeps_options(early_bad)


def test_setting_scores_area_and_final():
    s = search.setting_scores(_rows(0, [0.5, 0.5], 9.0) + _rows(1, [1.0, 0.0], 9.0, ret=2.0))
    assert s["keeps"] == 1 and not s["keeps_all"] and s["seeds"] == [0, 1]
    assert s["final"] > s["auc"] > 0  # rising curves: the end is above the average


def _scores(iqm, keeps, n=4):
    return {"final_iqm": iqm, "keeps": keeps, "seeds": list(range(n))}


def test_remedy_rule_normalises_by_the_baseline_and_requires_distinct_options():
    base = "diversity_coef=0.0, option_ent_floor=0.0"
    table = {
        base: {"hopper": _scores(1000, 4), "walker2d": _scores(2000, 1)},
        "diversity_coef=0.05, option_ent_floor=0.0": {"hopper": _scores(1500, 4),
                                                       "walker2d": _scores(3000, 2)},  # best, not distinct
        "diversity_coef=0.0, option_ent_floor=0.4": {"hopper": _scores(1100, 3),
                                                      "walker2d": _scores(2100, 3)},
        "interest": {"hopper": _scores(900, 4), "walker2d": _scores(1800, 4)},
    }
    sel = search.remedy_rule(table)
    assert sel["baseline"] == base
    assert abs(sel["normalised_iqm"]["interest"] - 0.9) < 1e-9
    assert sorted(sel["eligible"]) == ["diversity_coef=0.0, option_ent_floor=0.4", "interest"]
    assert sel["best"] == "diversity_coef=0.0, option_ent_floor=0.4" and not sel["rule_fallback"]
    for k in table:  # nobody distinct enough: the best normalised IQM, flagged
        for t in table[k]:
            table[k][t]["keeps"] = 0
    sel = search.remedy_rule(table)
    assert sel["rule_fallback"] and sel["best"] == "diversity_coef=0.05, option_ent_floor=0.0"


def _diag_rows(seed, share, adv, n=10):
    return [{"seed": seed, "env_steps": 1000 * (i + 1), "episode_return": float(i), "episodes": 1,
             "option_usage": share, "option_duration": 9.0, "diag/sample_share_by_option": share,
             "diag/adv_abs_by_option": adv, "diag/nongreedy_rate": 0.1 * seed} for i in range(n)]


def test_diagnosis_ranks_each_seeds_options_by_use_before_averaging():
    # seed 0 uses option 1 most, seed 1 option 0: rank 0 must pair 0.8 with 0.9 (and their |A|)
    rows = _diag_rows(0, [0.2, 0.8], [5.0, 1.0]) + _diag_rows(1, [0.9, 0.1], [2.0, 7.0])
    d = search.diagnosis(rows, 2)
    late = d["late"]
    np.testing.assert_allclose(late["sample_share_by_option"], [0.85, 0.15])
    np.testing.assert_allclose(late["adv_abs_by_option"], [1.5, 6.0])
    assert abs(late["nongreedy_rate"] - 0.05) < 1e-12 and d["distinct"] == 1 and d["seeds"] == 2
    assert abs(d["early"]["episode_return"] - 0.5) < 1e-12  # first 20 % of 10 updates: 0, 1


def test_diagnosis_names_keep_same_named_folders_of_two_tasks_apart():
    assert search.unique_names([Path("/r/hopper/remedy"), Path("/r/walker2d/remedy"), Path("/r/x")]) \
        == ["hopper/remedy", "walker2d/remedy", "x"]


@given(st.lists(st.lists(st.sampled_from("abc"), min_size=1, max_size=4), min_size=1, max_size=6,
                unique_by=tuple))
def test_diagnosis_names_are_unique_path_suffixes(paths):
    dirs = [Path("/base", *p) for p in paths]
    names = search.unique_names(dirs)
    assert len(set(names)) == len(names)
    for d, n in zip(dirs, names):
        assert d.as_posix().endswith("/" + n)
