"""Output folders: what counts as an oc-jax folder, and claiming one without losing the old one.

`claim_folder(out, overwrite)` creates `out`. An existing non-empty folder is replaced only with
`overwrite` and only when it is an oc-jax folder of an allowed kind (`folder_kind`: run, sweep or
evaluation folder); it is renamed aside to the hidden sibling `.<name>.replaced-<pid>` and deleted
by `Claim.commit()` once the new contents are safe, or renamed back by `Claim.rollback()` (which also
removes what the claim created). The host loop (loop.py), sweeps and `oc-jax eval` use it.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from oc_jax.run.metrics import METRICS_FILE

SWEEP_FILE = "sweep.yaml"
CONFIG_FILE = "config.yaml"


class RunDirError(ValueError):
    """A run/sweep folder cannot be used (one line)."""



def folder_kind(path: Path) -> str | None:
    """'run' (config.yaml + metrics.jsonl or checkpoints/), 'sweep' (sweep.yaml), 'eval'
    (eval.json or trace.csv) or None: what oc-jax may replace on --overwrite."""
    p = Path(path)
    if not p.is_dir():
        return None
    if (p / SWEEP_FILE).is_file():
        return "sweep"
    if (p / CONFIG_FILE).is_file() and ((p / METRICS_FILE).is_file() or (p / "checkpoints").is_dir()):
        return "run"
    if (p / "eval.json").is_file() or (p / "trace.csv").is_file():
        return "eval"
    return None


class Claim:
    """A folder this command writes into: `commit()` once the new contents are safe (deletes the
    replaced folder), `rollback()` otherwise (removes what this command created, renames the
    replaced folder back). Both are idempotent."""

    def __init__(self, path: Path, created: Path | None, aside: Path | None):
        self.path, self._created, self.aside = path, created, aside
        self.done = False

    def commit(self) -> None:
        if self.done:
            return
        self.done = True
        if self.aside is not None:
            shutil.rmtree(self.aside, ignore_errors=True)

    def rollback(self) -> None:
        if self.done:
            return
        self.done = True
        if self._created is not None:
            shutil.rmtree(self._created, ignore_errors=True)
        elif self.path.is_dir():  # an empty folder that existed: empty it again
            for child in self.path.iterdir():
                shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
        if self.aside is not None:
            os.rename(self.aside, self.path)


def claim_folder(out_dir: str | Path, overwrite: bool = False, kinds: tuple[str, ...] = ("run", "sweep"),
                 what: str = "run folder", hint: str = "choose another --out or pass --overwrite",
                 error: type[Exception] = RunDirError) -> Claim:
    """Create `out_dir` (an existing empty folder is used as is). An existing non-empty one is
    refused unless `overwrite` and it is an oc-jax folder of one of `kinds`; it is then renamed to
    the hidden sibling `.<name>.replaced-<pid>` until the claim is committed or rolled back."""
    out = Path(out_dir)
    aside = None
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise error(f"{what} '{out}' already exists and is not empty: {hint}")
        kind = folder_kind(out)
        if kind not in kinds:
            raise error(f"--overwrite: '{out}' is not an oc-jax {' or '.join(kinds)} folder "
                        f"({'a file' if not out.is_dir() else 'unknown contents'}); not replacing it, "
                        "choose another --out")
        aside = out.with_name(f".{out.name}.replaced-{os.getpid()}")
        if aside.exists():
            raise error(f"--overwrite: '{aside}' is in the way; remove it or choose another --out")
        os.rename(out, aside)
    created = None
    if not out.exists():
        created = out
        while not created.parent.exists():
            created = created.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        if aside is not None:
            os.rename(aside, out)
        raise error(f"{what} '{out}': cannot be created ({e.strerror})") from None
    return Claim(out, created, aside)
