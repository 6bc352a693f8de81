"""A sweep's tables and figures: cells.csv (one line per cell) and curves.png (binned mean and 95 %
bootstrap band per setting), read from the sweep folder (oc_jax/run/sweep_folder.py). Both are
written atomically, so parallel sweep processes never tear them.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from oc_jax.report.plots import plot_curves
from oc_jax.run.folders import write_text
from oc_jax.run.metrics import read_metrics
from oc_jax.run.sweep_folder import cell_dir, cell_status, read_spec
from oc_jax.run.sweep_spec import SweepSpec, cells, setting_label


def write_table(sweep_dir: Path, spec: SweepSpec) -> Path:
    """cells.csv from the cell folders (atomic, so parallel sweep processes never tear it)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    keys = list(spec.grid)
    w.writerow(["cell", "status", *keys, "seed", "final_return", "env_steps", "compile_seconds",
                "train_seconds", "group_size", "steps_per_second", "error"])
    for c in cells(spec):
        p = cell_dir(sweep_dir, c) / "summary.json"
        s = json.loads(p.read_text()) if p.is_file() else {}
        fr = (s.get("final_return") or {}).get(str(c.seed))
        w.writerow([c.name, cell_status(sweep_dir, c), *[c.setting[k] for k in keys], c.seed,
                    "" if fr is None else fr, s.get("env_steps_per_seed", ""),
                    s.get("compile_seconds", ""), s.get("train_seconds", ""), s.get("group_size", ""),
                    s.get("steps_per_second", ""), s.get("error", "")])
    write_text(Path(sweep_dir) / "cells.csv", buf.getvalue())
    return Path(sweep_dir) / "cells.csv"


def curves(sweep_dir: str | Path, by: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Finished cells' metric rows grouped by setting (all grid keys, or those in `by`), seeds merged."""
    spec = read_spec(sweep_dir)
    out: dict[str, list[dict[str, Any]]] = {}
    for c in cells(spec):
        if cell_status(Path(sweep_dir), c) != "done":
            continue
        setting = {k: v for k, v in c.setting.items() if by is None or k in by}
        out.setdefault(setting_label(setting), []).extend(read_metrics(cell_dir(Path(sweep_dir), c)))
    return out


def plot_sweep(sweep_dir: str | Path, path: str | Path | None = None) -> Path:
    """curves.png of the sweep's finished cells (default SWEEP_DIR/curves.png)."""
    spec = read_spec(sweep_dir)
    path = Path(path) if path is not None else Path(sweep_dir) / "curves.png"
    env = spec.base["env"]
    plot_curves(curves(sweep_dir), path, f"{env}: mean and 95% bootstrap CI over seeds",
                total_steps=spec.base["total_steps"])  # atomic (plots.save_figure)
    return path
