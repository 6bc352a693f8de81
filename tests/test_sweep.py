"""Sweeps end to end on a probe env: grid x seeds vmapped per program, failed cells, resume, plot."""

import csv
import json

import numpy as np
import pytest
import yaml

from oc_jax import sweep
from oc_jax.cli import main
from oc_jax.config import load, parse_overrides
from oc_jax.train import seed_keys

TINY = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "update_epochs=2",
        "total_steps=256", "iters_per_chunk=2", "episode_length=10", "hidden_sizes=[8]"]


def _rows(d):
    return [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """2 options x 2 learning rates (one absurd, so it goes non-finite) x 2 seeds = 8 cells."""
    out = tmp_path_factory.mktemp("sw") / "sweep"
    rc = main(["sweep", "--options", "1", "2", "--seeds", "2", "--grid", "lr=1e-3,1e37",
               "--set", *TINY, "--out", str(out), "--no-progress"])
    assert rc == 0
    return out


def test_sweep_writes_one_cell_per_setting_and_seed(swept):
    spec = sweep.read_spec(swept)
    assert spec.grid == {"num_options": [1, 2], "lr": [1e-3, 1e37]} and spec.seeds == [0, 1]
    table = list(csv.DictReader(open(swept / "cells.csv")))
    assert len(table) == 8
    status = {(int(r["num_options"]), float(r["lr"]), int(r["seed"])): r["status"] for r in table}
    assert all(status[(k, 1e-3, s)] == "done" for k in (1, 2) for s in (0, 1))
    for k in (1, 2):
        for s in (0, 1):  # the non-finite cells are failed, and only they
            assert status[(k, 1e37, s)] == "failed"
            summ = json.loads((swept / "cells" / f"num_options={k},lr=1e+37,seed={s}" / "summary.json")
                              .read_text())
            assert summ["error"].startswith("non-finite")
    d = swept / "cells" / "num_options=2,lr=0.001,seed=1"
    cfg = yaml.safe_load((d / "config.yaml").read_text())
    assert (cfg["num_options"], cfg["lr"], cfg["seed"], cfg["num_seeds"]) == (2, 1e-3, 1, 1)
    rows = _rows(d)
    assert [r["env_steps"] for r in rows] == [64, 128, 192, 256] and {r["seed"] for r in rows} == {1}
    assert len(rows[0]["option_usage"]) == 2
    summ = json.loads((d / "summary.json").read_text())
    assert summ["status"] == "done" and summ["group_size"] == 4 and "1" in summ["final_return"]
    assert (swept / "curves.png").stat().st_size > 1000


def test_sweep_cell_gets_the_key_and_hparams_of_a_train_run_with_that_seed():
    spec = sweep.make_spec(overrides=parse_overrides(TINY), options=[2], seeds=[3, 5],
                           grid={"lr": [1e-3, 3e-3]})
    cs = sweep.cells(spec)
    keys, hp = sweep._batch(cs)
    for i, c in enumerate(cs):
        np.testing.assert_array_equal(keys[i], seed_keys(c.seed, 1)[0])
        np.testing.assert_allclose(hp.lr[i], c.setting["lr"])
        assert c.config == load(None, {**parse_overrides(TINY), "num_options": 2, "lr": c.setting["lr"],
                                       "seed": c.seed})
    assert [(c.setting["lr"], c.seed) for c in cs] == [(1e-3, 3), (1e-3, 5), (3e-3, 3), (3e-3, 5)]
    assert len(sweep.groups(cs)) == 1  # traced keys share one program
    assert len(sweep.groups(sweep.cells(sweep.make_spec(options=[1, 2], seeds=1)))) == 2


def test_resume_skips_finished_cells_and_reruns_cut_off_ones(swept):
    done = swept / "cells" / "num_options=1,lr=0.001,seed=0"
    cut = swept / "cells" / "num_options=2,lr=0.001,seed=1"  # 2nd of 4 in its program, 1st of 1 now
    before = _rows(cut)
    stamp = [(done / f).stat().st_mtime_ns for f in ("metrics.jsonl", "summary.json")]
    (cut / "summary.json").unlink()  # as if the sweep was stopped while this cell ran
    (cut / "metrics.jsonl").write_text("")
    rc = main(["sweep", "--resume", str(swept), "--no-progress"])
    assert rc == 0
    assert [(done / f).stat().st_mtime_ns for f in ("metrics.jsonl", "summary.json")] == stamp
    after = _rows(cut)
    assert json.loads((cut / "summary.json").read_text())["status"] == "done"
    assert [r["env_steps"] for r in after] == [r["env_steps"] for r in before]
    np.testing.assert_allclose([r["loss/critic"] for r in after], [r["loss/critic"] for r in before],
                               rtol=1e-4)


def test_plot_redraws_sweeps_and_runs(swept, tmp_path):
    png = tmp_path / "c.png"
    assert main(["plot", str(swept), "--out", str(png), "--bin", "64"]) == 0
    assert png.stat().st_size > 1000
    labels = sweep.curves(swept)
    assert set(labels) == {"num_options=1, lr=0.001", "num_options=2, lr=0.001"}  # failed: left out
    assert {r["seed"] for r in labels["num_options=1, lr=0.001"]} == {0, 1}


@pytest.mark.parametrize("argv, msg", [
    (["sweep", "--grid", "foo=1,2"], "grid key 'foo': not a config key"),
    (["sweep", "--grid", "seed=1,2"], "grid key 'seed': host keys cannot be swept"),
    (["sweep", "--options", "0"], "num_options"),
    (["sweep", "--seeds", "0"], "sweep field 'seeds'"),
    (["sweep", "--resume", "/nonexistent/sweep"], "is not a sweep folder"),
    (["plot", "/nonexistent/run"], "neither a run folder"),
])
def test_bad_sweep_input_is_one_line_exit_2(argv, msg, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1


def test_existing_sweep_folder_is_not_overwritten(swept, capsys):
    assert main(["sweep", "--set", *TINY, "--out", str(swept), "--no-progress"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert (swept / "sweep.yaml").is_file()
