"""oc_jax/run/metrics.py: rows out of metric arrays, and read back, from a plain or archived folder."""

import gzip
import json

import numpy as np

from oc_jax.run.metrics import METRICS_FILE, final_returns, has_metrics, metric_rows, read_metrics


def test_rows_round_trip_plain_and_gzipped(tmp_path):
    metrics = {"env_steps": np.array([[10, 20], [10, 20]]),
               "episode_return": np.array([[np.nan, 1.5], [2.0, np.nan]])}
    rows = metric_rows(metrics, seeds=[3, 7])
    assert [(r["seed"], r["env_steps"]) for r in rows] == [(3, 10), (3, 20), (7, 10), (7, 20)]
    assert rows[0]["episode_return"] is None  # non-finite -> null
    text = "".join(json.dumps(r) + "\n" for r in rows)
    plain, archived = tmp_path / "plain", tmp_path / "archived"
    plain.mkdir()
    archived.mkdir()
    (plain / METRICS_FILE).write_text(text)
    with gzip.open(archived / (METRICS_FILE + ".gz"), "wt") as f:
        f.write(text)
    assert has_metrics(plain) and has_metrics(archived) and not has_metrics(tmp_path)
    assert read_metrics(plain) == rows
    assert read_metrics(archived) == rows
    assert final_returns(read_metrics(archived), [3, 7]) == {3: 1.5, 7: 2.0}
