"""experiments/studies/collapse_search.py: the termination-remedy search's specs, rule and table."""

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.studies import collapse_search as cs
from oc_jax.core.config import FIELD_KINDS
from oc_jax.run import sweep_spec


def _rows(seed, usage, duration, n=20, ret=1.0):
    return [{"seed": seed, "env_steps": 5000 * (i + 1), "episode_return": ret * i, "episodes": 1,
             "option_usage": usage, "option_duration": duration} for i in range(n)]


@pytest.mark.parametrize("name", cs.SPECS)
def test_the_search_specs_are_one_program_of_traced_settings_with_the_baseline(name):
    spec = sweep_spec.make_spec(name)
    cells = sweep_spec.cells(spec)
    assert len(sweep_spec.groups(cells)) == 1  # every grid key traced: one compiled program
    assert all(FIELD_KINDS[k] == "traced" for k in spec.grid)
    assert len(spec.seeds) == 8 and spec.base["total_steps"] == 299_008 and spec.note is None
    assert spec.base["physics"] == "auto" and spec.base["num_options"] == 2
    labels = {sweep_spec.setting_label(c.setting) for c in cells}
    assert len(labels) == 8 and cs.baseline_label(spec.grid) in labels


def _result(finals, keeps):
    n = len(finals)
    return {"final_iqm": float(np.mean(sorted(finals)[n // 4: n - n // 4])), "keeps": keeps,
            "seeds": list(range(n)), "finals": finals}


def test_rule_normalises_by_the_baseline_and_requires_distinct_options_on_every_task():
    base, a, b = "eta=0.1, x=0", "eta=0.0, x=0", "eta=0.0, x=1"
    table = {
        base: {"H": _result([100.0] * 8, 4), "W": _result([200.0] * 8, 4)},
        a: {"H": _result([300.0] * 8, 8), "W": _result([300.0] * 8, 5)},  # best IQM, 5/8 on W
        b: {"H": _result([120.0] * 8, 6), "W": _result([220.0] * 8, 7)},  # eligible
    }
    sel = cs.collapse_rule(table, base)
    assert abs(sel["normalised_iqm"][a] - (3.0 + 1.5) / 2) < 1e-12
    assert sel["eligible"] == [b] and sel["best"] == b and not sel["rule_fallback"]
    table[b]["W"]["keeps"] = 5  # now nobody is eligible: the most distinct seeds wins
    sel = cs.collapse_rule(table, base)
    assert sel["rule_fallback"] and sel["best"] == a  # 13 distinct seeds against 11 and 8
    table[a]["W"]["keeps"] = 3  # a tie on distinct seeds (11): the higher normalised IQM
    assert cs.collapse_rule(table, base)["best"] == a


def test_rule_ties_go_to_more_distinct_seeds_then_the_baseline():
    base, a = "eta=0.1", "eta=0.0"
    table = {base: {"H": _result([100.0] * 8, 6)}, a: {"H": _result([100.0] * 8, 6)}}
    assert cs.collapse_rule(table, base)["best"] == base
    table[a]["H"]["keeps"] = 7
    assert cs.collapse_rule(table, base)["best"] == a


def test_setting_result_and_table_from_per_seed_rows(tmp_path):
    rows = (_rows(0, [0.6, 0.4], 12.0) + _rows(1, [0.97, 0.03], 40.0, ret=2.0)
            + _rows(2, [0.5, 0.5], 3.0, ret=3.0))
    r = cs.setting_result(rows)
    assert r["keeps"] == 1 and r["seeds"] == [0, 1, 2]  # seed 1 one option, seed 2 too short
    assert r["iqm_lo"] <= r["final_iqm"] <= r["iqm_hi"]
    np.testing.assert_allclose(r["options"]["usage"][0], np.mean([0.6, 0.97, 0.5]))
    table = {"eta=0.1, beta_floor=0.0": {"Hopper-v5": r}, "eta=0.0, beta_floor=0.05": {"Hopper-v5": r}}
    sel = cs.collapse_rule(table, "eta=0.1, beta_floor=0.0")
    md = cs.write_table(tmp_path, sel)
    assert "(baseline)" in md and "**(selected)**" in md and "No setting had distinct" in md
    assert "Selected: `eta=0.1 beta_floor=0.0`" in md  # a tie: the baseline
    assert json.loads((tmp_path / "collapse_search.json").read_text())["best"] == sel["best"]


def test_select_rejects_a_missing_folder_with_status_2(tmp_path, capsys):
    assert cs.main(["select", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dirs" in err[0]
    assert cs.main(["select", str(tmp_path)]) == 2  # a folder without sweeps


@settings(max_examples=15, deadline=None)
@given(st.sampled_from([0.0, 0.1, 0.01]), st.sampled_from([0.0, 10.0, 25.5]),
       st.sampled_from([0.0, 0.05]), st.booleans())
def test_the_prepared_config_is_the_shipped_one_with_the_choice(eta, duration, floor, anneal):
    from oc_jax.core.config import load, to_dict

    now = to_dict(load(cs.SHIPPED))
    ent_floor = round(now["option_ent_floor"] + 0.1, 6)  # a key that always differs from the shipped one
    keys = {**{k: now[k] for k in cs.OPTION_KEYS}, "eta": eta,
            "beta_target_duration": duration, "beta_floor": floor, "anneal_eta": anneal,
            "option_ent_floor": ent_floor}
    change = cs.config_change(cs.SHIPPED, keys)
    assert "option_policy" not in change and change["option_ent_floor"] == ent_floor  # only what differs
    text = cs.shipped_config_text(cs.SHIPPED.read_text(), change, "the pick")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "oc_mujoco.yaml"
        path.write_text(text)
        got = to_dict(load(path))
    assert got == {**to_dict(load(cs.SHIPPED)), **keys}
    shipped = cs.SHIPPED.read_text().splitlines()
    assert [ln for ln in shipped if ln.startswith("#")] == [ln for ln in text.splitlines()
                                                          if ln.startswith("#") and ln != "# the pick"]


def test_compare_builds_the_comparison_from_each_folders_seed_rows(tmp_path, monkeypatch):
    ppo = _rows(0, [1.0], 1e9, ret=2.0) + _rows(1, [1.0], 1e9, ret=3.0)
    oc = _rows(0, [0.6, 0.4], 12.0) + _rows(1, [0.95, 0.05], 30.0, ret=4.0) + _rows(2, [0.5, 0.5], 9.0)
    monkeypatch.setattr(cs, "folder_rows", lambda d: {"ppo": ppo, "oc": oc}[Path(d).name])
    res = cs.compare("walker2d", Path("ppo"), {"OC 2": Path("oc")}, tmp_path)
    a, b = res["agents"]["OC 2"], res["agents"]["PPO"]
    assert len(a["final"]) == 3 and len(b["final"]) == 2
    x, y = np.array(a["final"])[:, None], np.array(b["final"])[None, :]
    assert a["poi"] == pytest.approx(np.mean((x > y) + 0.5 * (x == y)))
    assert a["poi_lo"] <= a["poi"] <= a["poi_hi"] and a["iqm_lo"] <= a["iqm"] <= a["iqm_hi"]
    assert a["options"]["distinct_seeds"] == 2  # seed 1: one option takes 95 % of the steps
    saved = json.loads((tmp_path / "walker2d" / "result.json").read_text())["agents"]
    assert saved["OC 2"]["final"] == a["final"] and saved["PPO"]["final"] == b["final"]
    assert "| walker2d | OC 2 | 3 |" in (tmp_path / "options_vs_ppo.md").read_text()


@pytest.mark.slow
def test_compare_writes_the_comparison_table_from_any_sweep_folders(tmp_path, capsys):
    from oc_jax.cli import main as cli

    tiny = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "update_epochs=1",
            "total_steps=256", "iters_per_chunk=2", "episode_length=10", "hidden_sizes=[8]"]
    assert cli(["sweep", "--seeds", "2", "--set", *tiny, "algo=ppo", "num_options=1", "--out",
                str(tmp_path / "ppo"), "--no-progress"]) == 0
    assert cli(["sweep", "--seeds", "3", "--set", *tiny, "--grid", "beta_floor=0.0,0.2", "--out",
                str(tmp_path / "oc"), "--no-progress"]) == 0
    out = tmp_path / "table"
    # one agent per folder: a folder of two settings is refused with one line, status 2
    assert cs.main(["compare", "--task", "hopper", "--ppo", str(tmp_path / "ppo"), "--agent",
                    f"OC 2={tmp_path / 'oc'}", "--out", str(out)]) == 2
    assert "2 settings" in capsys.readouterr().err
    assert cs.main(["compare", "--task", "hopper", "--ppo", str(tmp_path / "ppo"), "--agent",
                    f"OC 2={tmp_path / 'ppo'}", "--out", str(out)]) == 0
    res = json.loads((out / "hopper" / "result.json").read_text())
    ppo, oc = res["agents"]["PPO"], res["agents"]["OC 2"]
    assert ppo["final"] == oc["final"] and len(ppo["final"]) == 2 and oc["poi"] == 0.5
    assert {"iqm", "iqm_lo", "iqm_hi", "poi_lo", "poi_hi", "options"} <= set(oc)
    assert "| hopper | OC 2 |" in (out / "options_vs_ppo.md").read_text()
    for bad in (["--task", "nope"], ["--task", "hopper", "--agent", "x"]):
        argv = ["compare", "--ppo", str(tmp_path / "ppo"), "--agent", f"a={tmp_path / 'ppo'}",
                "--out", str(out), *bad]
        assert cs.main(argv) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
