"""metrics.jsonl rows: one JSON row per (seed, update), written by the host loop, read by reports.

`metric_rows` turns a chunk's metric arrays ([B, iters] per key) into rows; `read_metrics` reads a
run folder's rows back (from `metrics.jsonl.gz` where an archived folder keeps only that);
`forward_fill` and `final_returns` give each seed's last logged episode return (updates in which no
episode ended log NaN, written as null).
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

METRICS_FILE = "metrics.jsonl"


def to_py(x: Any) -> Any:
    """A numpy value -> JSON-able Python (non-finite floats -> None, arrays -> nested lists)."""
    x = np.asarray(x)
    if x.ndim == 0:
        v = x.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return [to_py(v) for v in x]


def metric_rows(metrics: dict[str, np.ndarray], seeds: list[int]) -> list[dict[str, Any]]:
    """[seeds, iters] metric arrays -> one JSON-able row per (seed, update), seed-major."""
    n_iter = np.asarray(metrics["env_steps"]).shape[1]
    rows = []
    for i, seed in enumerate(seeds):
        for t in range(n_iter):
            rows.append({"seed": seed, **{k: to_py(np.asarray(v)[i, t]) for k, v in metrics.items()}})
    return rows


def _metrics_file(run_dir: str | Path) -> Path:
    """`run_dir`/metrics.jsonl, or metrics.jsonl.gz when only the archived file is there."""
    plain = Path(run_dir) / METRICS_FILE
    archived = plain.with_name(METRICS_FILE + ".gz")
    return archived if not plain.is_file() and archived.is_file() else plain


def has_metrics(run_dir: str | Path) -> bool:
    """Whether `run_dir` holds metrics rows (metrics.jsonl, or an archived metrics.jsonl.gz)."""
    return _metrics_file(run_dir).is_file()


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of `run_dir`/metrics.jsonl, or of metrics.jsonl.gz when only that is there."""
    path = _metrics_file(run_dir)
    with (gzip.open(path, "rt") if path.suffix == ".gz" else open(path)) as f:
        return [json.loads(line) for line in f if line.strip()]


def forward_fill(values: np.ndarray) -> np.ndarray:
    """Carry the last finite value forward (updates in which no episode ended log NaN)."""
    out = np.array(values, dtype=float)
    for i in range(1, len(out)):
        if not np.isfinite(out[i]):
            out[i] = out[i - 1]
    return out


def final_returns(rows: list[dict[str, Any]], seeds: list[int]) -> dict[int, float | None]:
    """Last logged episode return per seed (forward-filled over updates where none ended)."""
    final = {}
    for seed in seeds:
        y = forward_fill(np.array([np.nan if r["episode_return"] is None else r["episode_return"]
                                   for r in rows if r["seed"] == seed]))
        final[seed] = float(y[-1]) if len(y) and np.isfinite(y[-1]) else None
    return final
