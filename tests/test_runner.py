"""The host shell end to end on a probe env: run folder, metrics per seed, curve, summary."""

import json

import yaml

from oc_jax.cli import main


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
