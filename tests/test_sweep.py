"""Sweeps end to end on a probe env: grid x seeds vmapped per program, failed cells, resume, plot."""

import csv
import json
import os
import time

import numpy as np
import pytest
import yaml

from oc_jax.cli import main
from oc_jax.core.config import load, parse_overrides
from oc_jax.core.train import seed_keys
from oc_jax.report import sweeps as sweep_report
from oc_jax.run import folders, sweep, sweep_folder, sweep_spec

pytestmark = pytest.mark.xdist_group("sweep")  # one worker: the `swept` fixture runs once

TINY = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "update_epochs=2",
        "total_steps=256", "iters_per_chunk=2", "episode_length=10", "hidden_sizes=[8]"]


def _rows(d):
    return [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """1 and 2 options x 2 learning rates (one absurd, so it goes non-finite) x 2 seeds = 8 cells,
    packed into one program (num_options traced, 2 options wide)."""
    out = tmp_path_factory.mktemp("sw") / "sweep"
    rc = main(["sweep", "--options", "1", "2", "--seeds", "2", "--grid", "lr=1e-3,1e37",
               "--set", *TINY, "--out", str(out), "--no-progress"])
    assert rc == 0
    return out


def test_sweep_writes_one_cell_per_setting_and_seed(swept):
    spec = sweep_folder.read_spec(swept)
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
    assert summ["status"] == "done" and summ["group_size"] == 8 and "1" in summ["final_return"]
    one = _rows(swept / "cells" / "num_options=1,lr=0.001,seed=1")  # packed, cut back to its own k
    assert set(one[0]) == set(rows[0]) and len(one[0]["option_usage"]) == 1
    assert one[0]["option_usage"] == [1.0] and len(one[0]["option_duration_hist"]) == 1
    assert json.loads((swept / "cells" / "num_options=1,lr=0.001,seed=1" / "summary.json")
                      .read_text())["num_options"] == 1
    assert (swept / "curves.png").stat().st_size > 1000


def test_sweep_cell_gets_the_key_and_hparams_of_a_train_run_with_that_seed():
    spec = sweep_spec.make_spec(overrides=parse_overrides(TINY), options=[2], seeds=[3, 5],
                                grid={"lr": [1e-3, 3e-3]})
    cs = sweep_spec.cells(spec)
    keys, hp = sweep._batch(cs)
    for i, c in enumerate(cs):
        np.testing.assert_array_equal(keys[i], seed_keys(c.seed, 1)[0])
        np.testing.assert_allclose(hp.lr[i], c.setting["lr"])
        assert c.config == load(None, {**parse_overrides(TINY), "num_options": 2, "lr": c.setting["lr"],
                                       "seed": c.seed})
    assert [(c.setting["lr"], c.seed) for c in cs] == [(1e-3, 3), (1e-3, 5), (3e-3, 3), (3e-3, 5)]
    assert len(sweep_spec.groups(cs)) == 1  # traced keys share one program
    two = sweep_spec.cells(sweep_spec.make_spec(options=[1, 2], seeds=1))
    assert len(sweep_spec.groups(two)) == 1 and len(sweep_spec.groups(two, pack=False)) == 2  # packed k
    cfg = sweep_spec.program_config(sweep_spec.groups(two)[0])
    assert (cfg.num_options, cfg.max_options) == (2, 2)
    assert sweep_spec.program_config(cs).max_options is None  # one option count: the plain program


def test_resume_skips_finished_cells_and_reruns_cut_off_ones(swept):
    done = swept / "cells" / "num_options=2,lr=0.001,seed=0"
    cut = swept / "cells" / "num_options=1,lr=0.001,seed=1"  # 2nd of 4 in its program, 1st of 1 now
    before = _rows(cut)
    stamp = [(done / f).stat().st_mtime_ns for f in ("metrics.jsonl", "summary.json")]
    (cut / "summary.json").unlink()  # as if the sweep was stopped while this cell ran
    folders.write_text(cut / "metrics.jsonl", "")  # (oc-jax's own truncation: a cell cut off early)
    with pytest.raises(sweep_spec.SweepError, match="matches no cell"):
        sweep.run_sweep(None, swept, resume=True, only={"lr": "5e-3"})
    rc = main(["sweep", "--resume", str(swept), "--no-progress", "--only", "lr=1e-3"])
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
    run_dir = swept / "cells" / "num_options=2,lr=0.001,seed=0"  # a cell is a plain run folder too
    pdf = tmp_path / "c.pdf"
    assert main(["plot", str(swept), str(run_dir), "--out", str(pdf), "--title", "t"]) == 0
    assert pdf.read_bytes()[:4] == b"%PDF"
    labels = sweep_report.curves(swept)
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


# ------------------------------------------------------------------------------------------------
# experiments/paper/figures.py, drawn from synthetic finished runs (no training)


def _load(name):
    import importlib

    return importlib.import_module(f"experiments.paper.{name}")


def _figures():
    return _load("figures")


def _fake_sweep(d, options, seeds, total, horizon, level):
    """A sweep folder whose cells hold made-up curves: return = level(k) * t / total + seed."""
    spec = sweep_spec.make_spec(config="configs/inverted_pendulum.yaml", overrides={"total_steps": total},
                                options=options, seeds=seeds)
    d.mkdir(parents=True)
    sweep_folder.write_spec(spec, d)
    for c in sweep_spec.cells(spec)[:-1]:  # the last cell stays pending
        cd = sweep_folder.cell_dir(d, c)
        cd.mkdir(parents=True)
        with open(cd / "metrics.jsonl", "w") as f:
            for t in range(horizon, total + 1, horizon):
                f.write(json.dumps({"seed": c.seed, "env_steps": t, "episodes": 2,
                                    "episode_return": level(c.config.num_options) * t / total + c.seed})
                        + "\n")
        (cd / "summary.json").write_text(json.dumps({"status": "done"}))
    return spec


def test_figure1_draws_finished_runs_marks_missing_panels_and_writes_csv(tmp_path):
    figs = _figures()
    _fake_sweep(tmp_path / "figure1" / "inverted_pendulum", [1, 2], [0, 1, 2], 50_000, 5000,
                lambda k: 1000 / k)
    assert figs.main(["figure1", "--draw-only", "--out", str(tmp_path), "--small"]) == 0
    for f in ("figure1.png", "figure1.pdf", "figure1_curves.csv", "figure1_seeds.csv",
              "figure1_final.csv", "figure1_final.md"):
        assert (tmp_path / f).stat().st_size > 100, f
    rows = list(csv.DictReader(open(tmp_path / "figure1_curves.csv")))
    one = [r for r in rows if r["curve"] == "1 option"]
    two = [r for r in rows if r["curve"] == "2 options"]
    assert len(one) == 10 and one[-1]["n_seeds"] == "3" and two[-1]["n_seeds"] == "2"  # 1 pending
    np.testing.assert_allclose([float(r["mean"]) for r in one], 1000 * np.arange(1, 11) / 10 + 1.0,
                               rtol=1e-3)  # seeds 0,1,2 -> +1 on average
    assert all(float(r["ci_low"]) <= float(r["mean"]) <= float(r["ci_high"]) for r in one)
    assert {r["task"] for r in rows} == {"inverted_pendulum"}  # walker2d / quadx: missing panels
    final = {r["curve"]: r for r in csv.DictReader(open(tmp_path / "figure1_final.csv"))}
    np.testing.assert_allclose(float(final["1 option"]["mean"]), 1001.0, rtol=1e-3)  # last 10 %: 1 bin
    np.testing.assert_allclose(float(final["2 options"]["iqm"]), 500.5, rtol=1e-3)


def _two_tiny_tasks(tmp_path):
    spec = {"set": parse_overrides(TINY), "options": [2], "seeds": 1}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump(spec))
    return [(n, tmp_path / "spec.yaml", tmp_path / "out" / n) for n in ("a", "b")]


STUB = """import signal, sys, time
signal.signal(signal.SIGINT, lambda *_: sys.exit(130))
time.sleep(float(sys.argv[1]))
sys.exit(int(sys.argv[2]))
"""


def test_task_jobs_run_side_by_side_fail_loudly_and_pass_signals_on(tmp_path, monkeypatch, capsys):
    """figures.py --task-jobs, with a stub in place of `oc-jax sweep --resume` (the real sweeps:
    the slow test below): the tasks' processes overlap, a failed one fails the call, and a SIGINT
    reaches every running process, after which the call exits 130 with one line."""
    import signal
    import sys
    import threading

    figs = _figures()
    tasks = _two_tiny_tasks(tmp_path)
    handler = signal.getsignal(signal.SIGINT)
    plan = {"a": (1.5, 0), "b": (1.5, 0)}
    monkeypatch.setattr(figs, "sweep_command", lambda out: [sys.executable, "-c", STUB,
                                                            *map(str, plan[out.name])])
    t0 = time.perf_counter()
    walls = figs.run_task_sweeps_at_once(tasks, jobs=2, seeds=None)
    assert set(walls) == {"a", "b"} and time.perf_counter() - t0 < 2.9  # side by side, not 3 s
    assert all((out / "sweep.yaml").is_file() for _, _, out in tasks)  # folders made up front
    plan["b"] = (0.1, 3)
    with pytest.raises(SystemExit, match="1 task sweep"):
        figs.run_task_sweeps_at_once(tasks, jobs=2, seeds=None)
    plan.update(a=(30, 0), b=(30, 0))
    threading.Timer(2.0, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as e:
        figs.run_task_sweeps_at_once(tasks, jobs=2, seeds=None)
    assert e.value.code == 130 and time.perf_counter() - t0 < 12  # both stubs stopped at once
    assert "rerun the same command to resume" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is handler  # put back


@pytest.mark.slow  # two `oc-jax sweep` processes compiling at once (~40 s on 2 cores)
def test_task_sweeps_run_side_by_side_as_real_sweeps(tmp_path):
    figs = _figures()
    tasks = _two_tiny_tasks(tmp_path)
    figs.run_task_sweeps_at_once(tasks, jobs=2, seeds=None)
    (cell,) = sweep_spec.cells(sweep_folder.read_spec(tasks[0][2]))
    a, b = (_rows(sweep_folder.cell_dir(out, cell)) for _, _, out in tasks)
    drop = [k for k in a[0] if "second" in k or k.endswith("per_s")]
    assert [{k: v for k, v in r.items() if k not in drop} for r in a] == \
           [{k: v for k, v in r.items() if k not in drop} for r in b]  # one program, same numbers


def test_figure1_panel_from_train_run_folders_stops_where_the_least_advanced_run_is(tmp_path):
    """--runs TASK=DIR: host-stepped runs trained one at a time (QuadX) feed a panel, grouped by
    num_options; unfinished runs are binned only up to the step all of them reached."""
    figs = _figures()
    for k, reached in ((1, 30_000), (2, 50_000)):
        d = tmp_path / f"quadx-{k}opt"
        d.mkdir()
        (d / "config.yaml").write_text(yaml.safe_dump(
            {"env": "pyflyt:QuadX-Waypoints-v4", "num_options": k, "total_steps": 50_000, "num_envs": 1,
             "horizon": 5000, "num_minibatches": 50}))
        (d / "metrics.jsonl").write_text("".join(
            json.dumps({"seed": 0, "env_steps": t, "episodes": 1, "episode_return": float(10 * k)}) + "\n"
            for t in range(5000, reached + 1, 5000)))
    runs = [f"quadx_waypoints={tmp_path / f'quadx-{k}opt'}" for k in (1, 2)]
    assert figs.main(["figure1", "--draw-only", "--out", str(tmp_path / "out"), "--runs", *runs]) == 0
    rows = [r for r in csv.DictReader(open(tmp_path / "out" / "figure1_curves.csv"))
            if r["task"] == "quadx_waypoints"]
    assert {r["curve"] for r in rows} == {"1 option", "2 options"}
    assert max(int(r["env_steps"]) for r in rows) == 30_000  # the 1-option run's last step
    assert {float(r["mean"]) for r in rows if r["curve"] == "2 options"} == {20.0}
    with pytest.raises(SystemExit):
        figs.main(["figure1", "--draw-only", "--out", str(tmp_path / "out"), "--runs", "nope=x"])
    with pytest.raises(SystemExit):
        figs.main(["figure1", "--draw-only", "--out", str(tmp_path / "out"), "--jobs-per-gpu", "0"])


def test_figure2_draws_ours_beside_sb3_from_run_folders(tmp_path):
    figs = _figures()
    _fake_sweep(tmp_path / "figure2" / "walker2d", None, [0, 1, 2], 20_000, 5000, lambda k: 100)
    for s in (0, 1):
        d = tmp_path / "figure2" / "sb3" / "walker2d" / f"seed={s}"
        d.mkdir(parents=True)
        (d / "metrics.jsonl").write_text("".join(
            json.dumps({"seed": s, "env_steps": t, "episode_return": 300.0, "episodes": 1}) + "\n"
            for t in range(2048, 20_481, 2048)))
        (d / "summary.json").write_text(json.dumps({"status": "done", "env_steps_per_seed": 20480}))
    cut = tmp_path / "figure2" / "sb3" / "walker2d" / "seed=2"  # cut off: resumable, not drawn
    cut.mkdir()
    (cut / "metrics.jsonl").write_text(json.dumps({"seed": 2, "env_steps": 2048, "episode_return": 1e4,
                                                   "episodes": 1}) + "\n")
    assert figs.sb3_curves(cut.parent)[1] == {"done": 2, "pending": 1, "unkept": 0, "missing": False,
                                              "total_steps": 20480}
    kept_summary_only = tmp_path / "only_summaries" / "seed=0"  # a finished seed, metrics not kept
    kept_summary_only.mkdir(parents=True)
    folders.write_text(kept_summary_only / "summary.json", json.dumps({"status": "done",
                                                                       "env_steps_per_seed": 20480}))
    assert figs.sb3_curves(kept_summary_only.parent)[1] == {
        "done": 0, "pending": 0, "unkept": 1, "missing": True, "total_steps": 0}
    assert figs.main(["figure2", "--draw-only", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "figure2.png").stat().st_size > 1000
    final = {r["curve"]: r for r in csv.DictReader(open(tmp_path / "figure2_final.csv"))}
    assert set(final) == {"ours: PPO", "SB3 PPO"} and final["SB3 PPO"]["n"] == "2"
    np.testing.assert_allclose(float(final["SB3 PPO"]["mean"]), 300.0)
    run = tmp_path / "quadx-ppo"  # --runs: a plain `oc-jax train` folder as our PPO curve
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump(
        {"env": "pyflyt:QuadX-Waypoints-v4", "algo": "ppo", "num_options": 1, "total_steps": 20_000,
         "num_envs": 1, "horizon": 2048, "num_minibatches": 32}))
    (run / "metrics.jsonl").write_text("".join(
        json.dumps({"seed": 0, "env_steps": t, "episodes": 1, "episode_return": 50.0}) + "\n"
        for t in range(2048, 20_481, 2048)))
    assert figs.main(["figure2", "--draw-only", "--out", str(tmp_path), "--tasks", "quadx_waypoints",
                      "--runs", f"quadx_waypoints={run}"]) == 0
    final = {(r["task"], r["curve"]): r for r in csv.DictReader(open(tmp_path / "figure2_final.csv"))}
    np.testing.assert_allclose(float(final["quadx_waypoints", "ours: PPO"]["mean"]), 50.0)


def test_sb3_ppo_writes_a_run_folder(tmp_path):
    pytest.importorskip("stable_baselines3", reason="the sb3 extra is not installed")
    s = _load("sb3_ppo").run_sb3("gym:InvertedPendulum-v5", 2048, 0, tmp_path / "sb3")
    rows = _rows(tmp_path / "sb3")
    assert s["status"] == "done" and rows[0]["env_steps"] == 2048 and rows[0]["episodes"] > 10
    assert 1 <= rows[0]["episode_return"] < 100  # random-ish policy: the pole falls quickly


def test_sb3_ppo_resumes_an_unfinished_run_from_its_checkpoint(tmp_path):
    pytest.importorskip("stable_baselines3", reason="the sb3 extra is not installed")
    sb3 = _load("sb3_ppo")
    d = tmp_path / "sb3"
    sb3.run_sb3("gym:InvertedPendulum-v5", 2048, 0, d, save_every=1)
    assert sb3.run_sb3("gym:InvertedPendulum-v5", 4096, 0, d)["env_steps_per_seed"] == 2048  # done: kept
    (d / "summary.json").unlink()  # as if killed after the first rollout's checkpoint
    f = folders.TrackedFile(d / "metrics.jsonl")  # a row after the checkpoint, then killed: re-collected
    f.write('{"seed": 0, "env_steps": 3000, "episode_return": 1.0, "episodes": 1}\n')
    f.flush()
    s = sb3.run_sb3("gym:InvertedPendulum-v5", 4096, 0, d)
    assert s["status"] == "done" and s["resumed_from_step"] == 2048 and s["env_steps_per_seed"] == 4096
    assert [r["env_steps"] for r in _rows(d)] == [2048, 4096]


def test_every_shipped_sweep_spec_is_valid():
    from pathlib import Path

    specs = sorted((Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.yaml"))
    assert len(specs) >= 10
    for p in specs:
        spec = sweep_spec.make_spec(p)  # validates every cell's config
        if p.stem.startswith("collapse_search"):  # the remedy search (tests/test_collapse_search.py)
            continue
        full = not p.stem.endswith("_small")
        assert not full or len(spec.seeds) >= 16, p.name  # the full figures: >= 16 seeds per curve
        if p.stem.startswith("figure1"):
            assert spec.grid["num_options"] in ([1, 2, 4], [1, 2]), p.name
            assert (spec.base["lr"], spec.base["epsilon"], spec.base["horizon"]) == (1e-4, 0.15, 5000)
        elif p.stem.startswith("compare_oc"):  # the options comparison: the option agent, diagnosed
            task = p.stem.split("_")[-1]
            ppo = sweep_spec.make_spec(p.with_name(f"compare_ppo_{task}.yaml"))
            assert spec.base["algo"] == "oc" and spec.base["diagnostics"], p.name
            assert {k: spec.base[k] for k in ("env", "total_steps", "horizon", "num_envs")} == \
                {k: ppo.base[k] for k in ("env", "total_steps", "horizon", "num_envs")}, p.name
            if p.stem.startswith("compare_oc_rate_"):  # a follow-up: the selected agent + the rate prior
                oc = sweep_spec.make_spec(p.with_name(f"compare_oc_{task}.yaml"))
                differ = {k for k in oc.base if oc.base[k] != spec.base[k]}
                assert "beta_target_duration" in differ <= {"beta_target_duration", "beta_reg_coef"}, \
                    (p.name, differ)
                assert spec.base["beta_target_duration"] > 0 and spec.seeds == oc.seeds, p.name
        else:
            assert spec.base["algo"] == "ppo", p.name


def test_a_cut_off_group_resumes_from_its_checkpoint_and_writes_the_rows_of_an_uninterrupted_sweep(
        tmp_path, monkeypatch):
    """A vmapped group checkpoints mid-run; stopped after 3 of 6 chunks (its rows of chunk 3 beyond
    the checkpoint of chunk 2, as after kill -9), resumed: every cell's rows are those of the
    sweep that ran through, and the group folder is gone."""
    from oc_jax.run import loop

    argv = ["sweep", "--options", "1", "2", "--seeds", "2", "--set", *TINY, "total_steps=384",
            "iters_per_chunk=1", "checkpoint_every=2", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "through")]) == 0
    real = loop.drive
    monkeypatch.setattr(sweep, "drive", lambda *a, **k: real(*a, **k, stop_after=3))
    cut = tmp_path / "cut"
    main([*argv, "--out", str(cut)])
    (gdir, names), = sweep_folder.cut_groups(cut)
    assert len(names) == 4 and not any((cut / "cells" / n / "summary.json").exists() for n in names)
    assert all(len(_rows(cut / "cells" / n)) == 3 for n in names)
    # as after kill -9 between checkpoints: the rows of chunk 3 are not covered by checkpoint 2
    import shutil
    shutil.rmtree(gdir / "checkpoints" / "3")
    monkeypatch.setattr(sweep, "drive", real)
    assert main(["sweep", "--resume", str(cut), "--no-progress"]) == 0
    for n in names:
        assert _rows(cut / "cells" / n) == _rows(tmp_path / "through" / "cells" / n), n
        s = json.loads((cut / "cells" / n / "summary.json").read_text())
        assert s["status"] == "done" and s["resumed_from_chunk"] == 2
    assert not (cut / "groups").exists()


def test_a_signal_after_the_last_chunk_of_a_sweep_is_not_swallowed(tmp_path, monkeypatch, capsys):
    """SIGTERM arriving as the last group finishes: every cell is done, and the exit is 143."""
    from oc_jax.run import loop

    real = loop.drive

    def drive_then_signal(driver, state, stop, **k):
        out = real(driver, state, stop, **k)
        stop.signum = 15  # after the loop's last look at the flag
        return out

    monkeypatch.setattr(sweep, "drive", drive_then_signal)
    out = tmp_path / "late"
    rc = main(["sweep", "--options", "2", "--seeds", "1", "--set", *TINY, "--out", str(out), "--no-progress"])
    assert rc == 143 and "as the sweep finished; it is complete" in capsys.readouterr().err
    summary = json.loads((out / "cells" / "num_options=2,seed=0" / "summary.json").read_text())
    assert summary["status"] == "done"
