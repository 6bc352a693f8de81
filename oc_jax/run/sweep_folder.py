"""A sweep folder on disk: its sweep.yaml, its cells' folders and their status.

    SWEEP_DIR/.oc-jax                    the ownership marker (kind: sweep; oc_jax/run/folders.py)
    SWEEP_DIR/sweep.yaml                 the resolved sweep: base config, grid, seeds
    SWEEP_DIR/cells.csv                  one line per cell (oc_jax/report/sweeps.py)
    SWEEP_DIR/curves.png                 binned mean +- 95 % bootstrap band per setting (report)
    SWEEP_DIR/cells/<cell>/config.yaml   the cell's resolved config (seed=s, num_seeds=1)
    SWEEP_DIR/cells/<cell>/metrics.jsonl one row per update, as `oc-jax train` writes
    SWEEP_DIR/cells/<cell>/summary.json  status done | failed (+ error), final return, group timing
    SWEEP_DIR/groups/<id>/cells.json     a running group's cells (one compiled program), in order
    SWEEP_DIR/groups/<id>/checkpoints/   its mid-run checkpoints (the vmapped state), removed once
                                         every cell of the group has its summary

Every file is written atomically (`folders.write_text`); each cell folder carries a run marker.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import yaml

from oc_jax.core.config import read_yaml, to_dict
from oc_jax.envs.registry import is_host_env
from oc_jax.run.folders import SWEEP_FILE, check_owned, clear_folder, remove_tree, write_marker, write_text
from oc_jax.run.sweep_spec import Cell, SweepError, SweepSpec, cells


def write_spec(spec: SweepSpec, out: Path) -> None:
    write_text(out / SWEEP_FILE, yaml.safe_dump(
        {"base": spec.base, "grid": spec.grid, "seeds": spec.seeds}, sort_keys=False))


def open_spec_folder(spec: SweepSpec, out: Path, prog: str) -> None:
    """Create sweep folder `out` holding `spec`, or check that an existing one holds this very sweep
    (its resolved cells compared, so config keys added since then default); then it resumes.
    A different sweep there is a one-line SystemExit naming `prog`."""
    if (out / SWEEP_FILE).is_file():
        if [(c.name, c.config) for c in cells(read_spec(out))] != [(c.name, c.config) for c in cells(spec)]:
            raise SystemExit(f"{prog}: '{out}' holds a different sweep (other size or settings); "
                             "use another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    if not any(out.iterdir()):
        write_marker(out, "sweep")
    write_spec(spec, out)


def read_spec(sweep_dir: str | Path) -> SweepSpec:
    p = Path(sweep_dir) / SWEEP_FILE
    if not p.is_file():
        raise SweepError(f"'{sweep_dir}' is not a sweep folder (no {SWEEP_FILE})")
    try:
        d = read_yaml(p.read_text(), f"'{p}'", SweepError)
        spec = SweepSpec(d["base"], d["grid"], d["seeds"])
    except (OSError, UnicodeDecodeError, KeyError, TypeError) as e:
        raise SweepError(f"'{p}': not a readable sweep spec ({type(e).__name__}: "
                         f"{(str(e).splitlines() or [''])[0][:120]}); keys base, grid, seeds") from None
    cells(spec)
    return spec


def cell_dir(sweep_dir: Path, cell: Cell) -> Path:
    return Path(sweep_dir) / "cells" / cell.name


def cell_status(sweep_dir: Path, cell: Cell) -> str:
    """'done', 'failed' (finished) or 'pending' (not run, or cut off mid-run)."""
    p = cell_dir(sweep_dir, cell) / "summary.json"
    if not p.is_file():
        return "pending"
    try:
        return json.loads(p.read_text()).get("status", "done")
    except json.JSONDecodeError:
        return "pending"


def check_rerun(sweep_dir: Path, pending: list[Cell]) -> None:
    """Before a sweep runs anything: every pending cell that will be rerun from scratch holds only
    files oc-jax wrote (`folders.check_owned`), else one line naming the first other one (a cut-off
    host cell with a checkpoint resumes instead, and leaves other files alone)."""
    resumed = {n for _, names in cut_groups(sweep_dir) for n in names}  # their groups resume them
    for c in pending:
        d = cell_dir(sweep_dir, c)
        if c.name in resumed:
            continue
        if d.is_dir() and not (is_host_env(c.config.env) and (d / "checkpoints").is_dir()):
            check_owned(d, "sweep cell", "folder", action="rerunning")


def start_cell(sweep_dir: Path, cell: Cell) -> Path:
    d = cell_dir(sweep_dir, cell)
    clear_folder(d, "sweep cell")  # a cut-off cell: only files oc-jax wrote (else one line)
    d.mkdir(parents=True)
    write_marker(d, "run")
    write_text(d / "config.yaml", yaml.safe_dump(to_dict(cell.config), sort_keys=False))
    return d


def write_summary(d: Path, summary: dict[str, Any]) -> None:
    write_text(d / "summary.json", json.dumps(summary, indent=2))


GROUPS_DIR = "groups"
GROUP_CELLS = "cells.json"


def group_dir(sweep_dir: Path, names: list[str]) -> Path:
    """The folder of a group of cells run as one program: named by a hash of its cells' names."""
    h = hashlib.sha256("\n".join(names).encode()).hexdigest()[:16]
    return Path(sweep_dir) / GROUPS_DIR / h


def start_group(sweep_dir: Path, cs: list[Cell]) -> Path:
    """A fresh group folder holding the list of its cells (a cut-off one of the same cells goes)."""
    d = group_dir(sweep_dir, [c.name for c in cs])
    remove_tree(d)
    d.mkdir(parents=True)
    write_text(d / GROUP_CELLS, json.dumps([c.name for c in cs]))
    return d


def group_cells(d: Path) -> list[str] | None:
    """The cell names of group folder `d`, in program order (None: not a readable group folder)."""
    try:
        names = json.loads((d / GROUP_CELLS).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        return None
    return names if group_dir(d.parent.parent, names) == d else None


def cut_groups(sweep_dir: Path) -> list[tuple[Path, list[str]]]:
    """The group folders of `sweep_dir` left by a cut-off run: (folder, its cell names), sorted."""
    root = Path(sweep_dir) / GROUPS_DIR
    if not root.is_dir():
        return []
    out = []
    for d in sorted(root.iterdir()):
        names = group_cells(d) if d.is_dir() else None
        if names:
            out.append((d, names))
    return out


def remove_group(d: Path) -> None:
    """A finished group's folder (its checkpoints); the groups/ folder too once it is empty."""
    remove_tree(d)
    try:
        d.parent.rmdir()
    except OSError:
        pass
