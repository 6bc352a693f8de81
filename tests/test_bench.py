"""experiments/bench.py smoke test (CPU): the table and JSON are well formed; no speed is asserted."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("bench", ROOT / "experiments" / "bench.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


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
