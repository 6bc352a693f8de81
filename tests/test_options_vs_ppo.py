"""experiments/studies/options_vs_ppo.py: the report step's math against direct numpy references (no
training)."""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.studies import options_vs_ppo as ovp

ROOT = Path(__file__).resolve().parents[1]


def _poi_loop(x, y):
    return np.mean([1.0 if a > b else 0.5 if a == b else 0.0 for a, b in itertools.product(x, y)])


def test_probability_of_improvement_matches_the_pairwise_definition_with_ties():
    rng = np.random.default_rng(0)
    x = rng.integers(0, 5, 7).astype(float)  # small integers: many ties
    y = rng.integers(0, 5, 5).astype(float)
    assert ovp.probability_of_improvement(x, y) == pytest.approx(_poi_loop(x, y))
    assert ovp.probability_of_improvement([3.0, 4.0], [1.0, 2.0]) == 1.0
    assert ovp.probability_of_improvement([1.0], [1.0]) == 0.5
    # P(X > Y) + P(Y > X) = 1 (ties split)
    assert ovp.probability_of_improvement(x, y) + ovp.probability_of_improvement(y, x) == pytest.approx(1)


def test_poi_ci_is_the_bootstrap_of_independently_resampled_seeds():
    rng = np.random.default_rng(1)
    x, y = rng.normal(1.0, 1.0, 8), rng.normal(0.0, 1.0, 6)
    lo, hi = ovp.poi_ci(x, y, n_resamples=500, seed=3)
    # the same resampling written out directly
    r = np.random.default_rng(3)
    xi, yi = r.integers(0, 8, (500, 8)), r.integers(0, 6, (500, 6))
    ref = [_poi_loop(x[a], y[b]) for a, b in zip(xi, yi)]
    assert (lo, hi) == pytest.approx((np.quantile(ref, 0.025), np.quantile(ref, 0.975)))
    assert lo <= ovp.probability_of_improvement(x, y) <= hi
    assert np.isnan(ovp.poi_ci(x[:1], y)[0])


def _rows(seed, usage, duration, n=20):
    return [{"seed": seed, "env_steps": 1000 * (i + 1), "episode_return": float(i), "episodes": 1,
             "option_usage": usage, "option_duration": duration, "switch_rate": 0.1,
             "option_collapse": 0.0} for i in range(n)]


def test_option_summary_sorts_usage_per_seed_and_counts_distinct_seeds():
    rows = (_rows(0, [0.7, 0.3], 12.0) + _rows(1, [0.2, 0.8], 9.0)  # distinct (sorted: 0.8 / 0.2)
            + _rows(2, [0.97, 0.03], 40.0)  # one option takes the steps
            + _rows(3, [0.5, 0.5], 3.0))  # short options
    s = ovp.option_summary(rows)
    np.testing.assert_allclose(s["usage"], [np.mean([0.7, 0.8, 0.97, 0.5]), np.mean([0.3, 0.2, 0.03, 0.5])])
    assert s["duration"] == pytest.approx(np.mean([12.0, 9.0, 40.0, 3.0]))
    assert (s["distinct_seeds"], s["seeds"]) == (2, 4)


def test_agent_result_and_report(tmp_path):
    total = 20_000
    ppo = [r for s in range(4) for r in _rows(s, [1.0], 50.0)]
    oc = [dict(r, episode_return=r["episode_return"] + 5.0) for s in range(4)
          for r in _rows(s, [0.6, 0.4], 20.0)]
    p = ovp.agent_result(ppo, total, None, n_resamples=200)
    o = ovp.agent_result(oc, total, np.array(p["final"]), n_resamples=200)
    # final = mean of the last 10 % of the 5000-step bins (here the last bin: bins average 5 rows)
    assert p["final"] == pytest.approx([17.0] * 4) and o["final"] == pytest.approx([22.0] * 4)
    assert o["poi"] == 1.0 and p["iqm"] == pytest.approx(17.0)
    (tmp_path / "walker2d").mkdir()
    (tmp_path / "walker2d" / "result.json").write_text(json.dumps(
        {"total_steps": total, "agents": {"PPO": p, "OC 2": o}}))
    ovp.report(tmp_path)
    md = (tmp_path / "options_vs_ppo.md").read_text()
    assert "| walker2d | OC 2 | 4 | 22 [22, 22] |" in md and "| 1.29 |" in md
    assert (tmp_path / "options_vs_ppo.png").stat().st_size > 0
    # `report` on a folder that keeps a task's result.json without its cells leaves it as it is
    before = (tmp_path / "walker2d" / "result.json").read_bytes()
    assert ovp.main(["report", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "walker2d" / "result.json").read_bytes() == before


def test_parallel_tasks_get_one_gpu_each_and_the_same_size(tmp_path, monkeypatch):
    calls = []

    def fake_run(cmd, env, cwd):
        calls.append((cmd, env["CUDA_VISIBLE_DEVICES"]))
        return type("R", (), {"returncode": 0})()

    monkeypatch.setattr(ovp.subprocess, "run", fake_run)
    rc = ovp._run_parallel(["walker2d", "hopper", "ant"], tmp_path, 2, ["--steps", "10", "--seeds", "2"])
    assert rc == 0 and len(calls) == 3
    assert sorted(c[0][c[0].index("--tasks") + 1] for c in calls) == ["ant", "hopper", "walker2d"]
    assert {g for _, g in calls} <= {"0", "1"}
    assert all(c[-4:] == ["--steps", "10", "--seeds", "2"] for c, _ in calls)
    assert (tmp_path / "options_vs_ppo.md").is_file()  # the report is redrawn at the end


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 20_000), st.integers(1, 512))
def test_paper_envs_is_the_largest_divisor_of_the_horizon_within_num_envs(horizon, num_envs):
    n = ovp.paper_envs(horizon, num_envs)
    assert horizon % n == 0 and 1 <= n <= num_envs
    assert not any(horizon % d == 0 for d in range(n + 1, min(num_envs, horizon) + 1))


def test_task_specs_agents_take_the_ppo_env_and_keep_the_paper_config():
    specs = ovp.task_specs("hopper", 50_000, 4, 8, {}, remedy={"diversity_coef": 0.05},
                           agents=("ppo", "paper", "remedy"))
    assert sorted(specs) == ["paper", "ppo", "remedy"]
    ppo, paper, rem = specs["ppo"].base, specs["paper"].base, specs["remedy"].base
    assert ppo["env"] == paper["env"] == rem["env"] == "Hopper-v5"  # the v5 task, not the brax port
    assert rem["physics"] == ppo["physics"] and rem["diversity_coef"] == 0.05
    assert rem["option_policy"] == "softmax" and specs["remedy"].grid["num_options"] == [2]
    # the paper's agent: its own config (epsilon-greedy, T = 5000, lr 1e-4), 2 options
    assert (paper["option_policy"], paper["horizon"], paper["lr"]) == ("epsilon_greedy", 5000, 1e-4)
    assert paper["num_options"] == 2 and paper["num_envs"] == 8 and not paper["normalize_obs"]
    assert not (paper["diagnostics"] or rem["diagnostics"] or ppo["diagnostics"])
    diag = ovp.task_specs("hopper", 50_000, 4, 128, {}, agents=("ppo", "paper", "oc"), diagnostics=True)
    assert diag["paper"].base["num_envs"] == 125 and diag["paper"].base["horizon"] == 5000
    assert diag["paper"].base["diagnostics"] and diag["oc"].base["diagnostics"]
    assert not diag["ppo"].base["diagnostics"]
    with pytest.raises(SystemExit, match="--remedy"):
        ovp.task_specs("hopper", 50_000, 4, 8, {}, agents=("ppo", "remedy"))
