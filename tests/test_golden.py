"""Refactors keep metrics bit-identical: a few small runs hash to what they hashed before.

The hashes in tests/golden/metrics_sha256.json were recorded with `python tests/golden/record.py
--write`, one set per machine (CPU model and vector extensions, `record.machine()`) and jax version,
each from a commit before the refactors they guard; where this machine or jax version has no set,
the test skips and says so (XLA's CPU code, hence the last bits, may differ there)."""

import sys
from importlib.metadata import version
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import record  # noqa: E402

GOLDEN = record.recorded()
WHERE = f"jax {version('jax')} on '{record.machine()}'"


@pytest.mark.skipif(not GOLDEN, reason=f"no hashes recorded for {WHERE}")
# pendulum_2opt steps brax's MJX port: MJX compiles for a minute on a 2-core CPU, so it runs with
# -m slow (the learner's bits are guarded here by the C-engine and host runs)
@pytest.mark.parametrize("name", [pytest.param("pendulum_2opt", marks=pytest.mark.slow),
                                  "default_v5_2opt", "host_pendulum_v1"])
def test_metrics_hash_unchanged(name, tmp_path):
    if name not in GOLDEN:
        pytest.skip(f"{name}: no hash recorded for {WHERE}")
    assert record.run(name, tmp_path) == GOLDEN[name], f"{name}: metrics.jsonl changed"
