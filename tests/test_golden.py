"""Refactors keep metrics bit-identical: a few small runs hash to what they hashed before.

The hashes in tests/golden/metrics_sha256.json were recorded with `python tests/golden/record.py
--write`, one set per jax version, on x86_64 CPUs; a jax version with no recorded set, or another
machine, is skipped (the numbers may legitimately differ in the last bits there)."""

import platform
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import record  # noqa: E402

GOLDEN = record.load()["jax"]
JAX = version("jax")


@pytest.mark.skipif(JAX not in GOLDEN or platform.machine() != "x86_64",
                    reason=f"hashes recorded for jax {', '.join(GOLDEN)} on x86_64, not jax {JAX}")
@pytest.mark.parametrize("name", ["pendulum_2opt", "default_v5_2opt", "host_pendulum_v1"])
def test_metrics_hash_unchanged(name, tmp_path):
    if name not in GOLDEN[JAX]:
        pytest.skip(f"{name}: no hash recorded for jax {JAX}")
    assert record.run(name, tmp_path) == GOLDEN[JAX][name], f"{name}: metrics.jsonl changed"
