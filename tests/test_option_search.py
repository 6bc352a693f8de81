"""experiments/option_search.py: the rule that decides whether a setting keeps its options."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("option_search", ROOT / "experiments" / "option_search.py")
search = importlib.util.module_from_spec(spec)
spec.loader.exec_module(search)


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
