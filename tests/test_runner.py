"""The host shell end to end on a probe env: run folder, metrics per seed, curve, summary."""

import json

import yaml

from oc_jax.cli import main
from oc_jax.run.folders import write_marker, write_text


def test_train_cli_writes_run_folder(tmp_path):
    out = tmp_path / "run"
    rc = main(["train", "--seeds", "2", "--out", str(out), "--no-progress", "--set",
               "env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4",
               "total_steps=512", "iters_per_chunk=2", "episode_length=10", "hidden_sizes=[8]",
               "tensorboard=true"])
    assert rc == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 * 8 and {r["seed"] for r in rows} == {0, 1}
    for key in ("env_steps", "episode_return", "episode_length", "option_duration",
                "termination_rate", "loss/policy", "loss/termination", "loss/critic", "option_usage"):
        assert key in rows[0]
    assert [r["env_steps"] for r in rows if r["seed"] == 0] == [64 * (i + 1) for i in range(8)]
    assert rows[-1]["episode_length"] == 10.0  # counter never terminates: every episode is truncated
    assert yaml.safe_load((out / "config.yaml").read_text())["env"] == "probe_counter"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["env_steps_per_seed"] == 512
    assert (out / "reward_curve.png").stat().st_size > 1000
    assert any((out / "tb").glob("events.out.tfevents.*"))


def _interrupt_while_compiling(tmp_path, argv, marker, sig):
    """Start `oc-jax ARGV`, wait until `marker()` (the folder made just before the compile), signal."""
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path

    p = subprocess.Popen([sys.executable, "-m", "oc_jax", *argv], cwd=Path(__file__).resolve().parents[1],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while not marker():
        assert p.poll() is None and time.time() < deadline, p.communicate()
        time.sleep(0.01)
    os.kill(p.pid, sig)
    _, err = p.communicate(timeout=120)
    return p.returncode, err


TINY = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "iters_per_chunk=2",
        "episode_length=10", "hidden_sizes=[8]", "total_steps=6400"]


def test_sigint_during_the_compile_exits_130_and_leaves_no_folder(tmp_path):
    """Ctrl-C during the compile used to end in a segfault (139) and a half-made folder."""
    import signal

    out = tmp_path / "run"
    rc, err = _interrupt_while_compiling(
        tmp_path, ["train", "--no-progress", "--out", str(out), "--set", *TINY], (out / "config.yaml").exists,
        signal.SIGINT)
    assert rc == 130, err
    assert "Segmentation" not in err and "Traceback" not in err and "during the compile" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_sigterm_during_a_sweep_compile_exits_143_and_puts_the_old_sweep_back(tmp_path):
    import hashlib
    import signal

    out = tmp_path / "sweep"
    out.mkdir()
    write_marker(out, "sweep")  # an old sweep folder, to be replaced
    write_text(out / "sweep.yaml", "base: {}\n")
    write_text(out / "cells.csv", "cell,status\n")
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()}
    rc, err = _interrupt_while_compiling(
        tmp_path, ["sweep", "--options", "1", "2", "--set", *TINY, "--out", str(out), "--overwrite",
                   "--no-progress"], lambda: any(tmp_path.glob(".sweep.replaced-*")), signal.SIGTERM)
    assert rc == 143, err
    assert "Segmentation" not in err and "Traceback" not in err
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["sweep"]
