"""experiments/bench smoke tests (CPU): the tables, JSON rows and their arithmetic are well formed; no
speed is asserted."""

import json
import math
from pathlib import Path

import pytest

from experiments.bench import profile as prof
from experiments.bench import step as bench
from experiments.bench import sweep

ROOT = Path(__file__).resolve().parents[1]


def test_bench_writes_a_row_with_ratios(tmp_path, capsys):
    out, md = tmp_path / "b.json", tmp_path / "b.md"
    bench.main(["--env", "probe_counter", "--num-envs", "8", "--seeds", "2", "--options", "2",
                "--rollout-length", "4", "--iters-per-chunk", "1", "--out", str(out), "--md", str(md)])
    res = json.loads(out.read_text())
    assert res["meta"]["jax"] and res["meta"]["rollout_length"] == 4
    rows = res["rows"]
    assert [(r["env"], r["num_envs"], r["seeds"], r["num_options"]) for r in rows] == [
        ("probe_counter", 8, 2, 2)]
    for r in rows:
        assert r["ceiling_sps"] > 0 and r["train_sps"] > 0 and r["compile_s"] > 0
        assert r["ratio"] == pytest.approx(r["train_sps"] / r["ceiling_sps"])
    table = md.read_text().splitlines()
    assert table[0].startswith("# oc-jax throughput benchmark") and "ours/ceiling" in table[4]
    assert len([line for line in table if line.startswith("| probe_counter |")]) == 1
    assert "probe_counter" in capsys.readouterr().out


def test_bench_sb3_peer_rejects_envs_without_a_gymnasium_version(capsys):
    with pytest.raises(SystemExit):
        bench.main(["--env", "probe_counter", "--sb3-steps", "2048"])
    err = capsys.readouterr().err
    assert "--sb3-steps" in err and "probe_counter" in err and "inverted_pendulum, walker2d" in err


@pytest.mark.slow  # two updates compiled twice (~40 s); the profile's parts test stays in the default suite
def test_profile_update_baseline_ab_writes_both_step_times(tmp_path):
    """bench profile --baseline: the current update against a learner.py file, one row per config."""
    out = tmp_path / "ab.jsonl"
    prof.main(["--baseline", str(ROOT / "oc_jax" / "core" / "learner.py"), "--reps", "1", "--out", str(out),
               "--config", "default", "--set", "env=probe_counter", "total_steps=64", "horizon=32",
               "num_envs=4", "num_minibatches=2", "update_epochs=2"])
    (row,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert row["config"] == "default" and row["env"] == "probe_counter"
    assert row["epochs"] == 2 and row["minibatches"] == 2
    # (update - prepare) / steps: at this toy size and one rep the difference is timing noise and
    # may fall below 0 on a loaded machine, so only its form is checked here
    assert all(math.isfinite(row[k]) for k in ("per_minibatch_step_ms", "per_minibatch_step_ms_baseline"))
    assert row["ratio"] == pytest.approx(row["per_minibatch_step_ms"] / row["per_minibatch_step_ms_baseline"])
    with pytest.raises(SystemExit) as e:
        prof.main(["--baseline", str(tmp_path / "missing.py"), "--out", str(out)])
    assert e.value.code == 2 and len(out.read_text().splitlines()) == 1


@pytest.mark.slow  # five parts compiled (~50 s); test_bench_writes_a_row_with_ratios stays
def test_profile_update_writes_each_part_of_an_iteration(tmp_path):
    """bench profile (no --baseline): one row per config with the rollout / targets / minibatch
    loop times and each part's compile seconds."""
    out = tmp_path / "parts.jsonl"
    prof.main(["--reps", "1", "--out", str(out), "--config", "default", "--set", "env=probe_counter",
               "total_steps=64", "horizon=32", "num_envs=4", "num_minibatches=2", "update_epochs=2"])
    (row,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert row["env"] == "probe_counter" and row["horizon"] == 32
    assert set(row["compile_s"]) == {"iteration", "rollout", "prepare", "update", "sgd_step"}
    assert all(v > 0 for v in row["compile_s"].values())
    assert row["rollout_s"] > 0 and row["iteration_s"] > 0
    assert row["per_minibatch_step_ms"] == pytest.approx(1e3 * row["minibatch_loop_s"] / (2 * 2))


@pytest.mark.slow  # two sweep benches side by side (~50 s); test_bench_writes_a_row_with_ratios stays
def test_bench_sweep_rows_under_a_shared_gpu_lock(tmp_path):
    """bench sweep writes one row per agent count as it goes; with --gpu-lock the device-executing
    sections take that file lock (the lock file exists afterwards)."""
    out, lock = tmp_path / "rows", tmp_path / "gpu.lock"
    sweep.main(["--env", "inverted_pendulum", "--seeds", "1", "2", "--no-ceilings", "--chunks", "1",
                "--gpu-lock", str(lock), "--out", str(out), "--set", "env=probe_counter", "total_steps=64",
                "horizon=32", "num_envs=4", "num_minibatches=2", "update_epochs=1", "iters_per_chunk=1"])
    rows = [json.loads(line) for line in out.with_suffix(".jsonl").read_text().splitlines()]
    assert [r["agents"] for r in rows] == [1, 2]
    assert all(r["train_sps"] > 0 and r["compile_s"] > 0 for r in rows)
    assert lock.exists() and "| inverted_pendulum |" in out.with_suffix(".md").read_text()


def test_engines_rollout_timer_counts_every_callback_of_the_c_engine():
    from experiments.bench import engines
    from oc_jax.core.config import load, parse_overrides
    from oc_jax.core.train import make_train

    cfg = load("inverted_pendulum", parse_overrides(["num_envs=2", "horizon=16", "num_minibatches=1"]))
    dt, spent, _ = engines._timed_rollouts(cfg, reps=2)
    assert cfg.env == "InvertedPendulum-v5" and cfg.rollout_length == 8
    assert spent["step"][0] == 2 * cfg.rollout_length  # one batched step per rollout step
    assert 0 < spent["step"][1] + spent["reset"][1] < dt
    eng = make_train(cfg).env.unwrapped.engine  # the process's one engine of the task
    assert "step" not in vars(eng) and "reset" not in vars(eng)  # the spies are gone again


def test_engines_ceiling_row_is_host_seconds_over_the_sum_of_the_floor(tmp_path, monkeypatch):
    from experiments.bench import engines

    calls = []

    def fake_rollouts(cfg, reps=1):
        calls.append((cfg.env, reps))
        if cfg.env == "probe_counter":
            return 0.25, {"step": [0, 0.0], "reset": [0, 0.0]}, cfg
        return 4.0, {"step": [reps * cfg.rollout_length, 2.5], "reset": [10, 0.1]}, cfg

    monkeypatch.setattr(engines, "_timed_rollouts", fake_rollouts)
    shapes = []
    monkeypatch.setattr(engines, "_trivial_callback_ms", lambda shape, n: shapes.append(shape) or 0.2)
    out = tmp_path / "rows.jsonl"
    engines.ceiling(out, 15_000, {"train_seconds": 5.0},
                    {"train_seconds": 10.0, "host": {"update_seconds": 1.0}}, "test")
    row = json.loads(out.read_text().splitlines()[-1])
    assert calls == [("Walker2d-v5", 3), ("probe_counter", 3)]
    assert shapes == [(8, 83)]  # Walker2d-v5's per-step operand: 2 x 29 + 6 + 9 + 9 + 1 uint32
    handover = 3 * 625 * 0.2 / 1e3
    assert row["callback_handover_s"] == round(handover, 2)
    floor = 2.6 + handover + 0.25 + 1.0
    assert row["native_floor_s"] == round(floor, 2)
    assert row["native_ceiling_over_host"] == round(10.0 / floor, 2)
    assert row["native_over_host"] == 2.0 and row["note"] == "test"
