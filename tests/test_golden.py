"""Refactors keep metrics bit-identical: a few small runs hash to what they hashed before.

The hashes in tests/golden/metrics_sha256.json were recorded with `python tests/golden/record.py
--write` for one jax version on x86_64 CPUs; on another jax version or machine the test is skipped
(the numbers may legitimately differ in the last bits there)."""

import json
import platform
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import record  # noqa: E402

GOLDEN = json.loads(record.GOLDEN.read_text())


@pytest.mark.skipif(version("jax") != GOLDEN["jax"] or platform.machine() != "x86_64",
                    reason=f"hashes recorded for jax {GOLDEN['jax']} on x86_64")
@pytest.mark.parametrize("name", ["pendulum_2opt", "host_pendulum_v1"])
def test_metrics_hash_unchanged(name, tmp_path):
    assert record.run(name, tmp_path) == GOLDEN["runs"][name], f"{name}: metrics.jsonl changed"
