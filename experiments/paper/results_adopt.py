"""Record the committed results folders as oc-jax's own (`folders.adopt`), on git's word.

Every folder under experiments/results/ holds what an oc-jax command or experiments script wrote,
and each keeps a manifest (`.oc-jax.files`, oc_jax/run/folders.py) so that a script asked to write
it again may replace those files and no other. A folder written before manifests, copied in from
another machine, or with a file committed by hand has none, or one that does not list every file;
this command records the files such a folder holds now. The proof that they are the project's own
data is git's: a folder is adopted only if every file in it is tracked and unmodified (`git
status` names nothing in it: no untracked, ignored, changed or staged file). Any other folder is
refused with one line and nothing is written, so a file of someone's that is not committed is never
recorded as oc-jax's.

    python -m experiments.paper.results_adopt [DIR ...]

With no DIR: every folder under experiments/results/ whose files are not all in its manifests
(`needs_adopting`; tests/test_results_owned.py checks that none is). Each marked folder inside one
(a sweep's cells, an evaluation) keeps its own manifest and is adopted on its own, innermost first.
Prints one line per folder adopted; commit the manifests (and markers) it writes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from oc_jax.boundary import run_main
from oc_jax.run.folders import MARKER, adopt, first_foreign, read_manifest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "experiments" / "results"


def data_folders(results: Path = RESULTS) -> list[Path]:
    """The folders directly under `results` that hold at least one file."""
    return [d for d in sorted(results.iterdir()) if d.is_dir() and not d.is_symlink()
            and any(f.is_file() for f in d.rglob("*"))]


def owned_folders(folder: Path) -> list[Path]:
    """`folder` and each marked folder inside it, innermost first: the folders with a manifest of
    their own."""
    marked = [Path(d) for d, _, files in os.walk(folder) if MARKER in files and Path(d) != folder]
    return sorted(marked, key=lambda p: len(p.parts), reverse=True) + [folder]


def unowned(folder: Path) -> tuple[Path, str] | None:
    """The first file in `folder` (or a marked folder inside it) that its manifest does not list as
    it is, with why; None when every file is oc-jax's by its manifest."""
    for d in owned_folders(folder):
        if read_manifest(d) is None:
            return d, f"has no manifest ({d / '.oc-jax.files'})"
    return first_foreign(folder)


def needs_adopting(results: Path = RESULTS) -> list[Path]:
    """The data folders under `results` whose files are not all in their manifests."""
    return [d for d in data_folders(results) if unowned(d) is not None]


def not_committed(folder: Path, repo: Path) -> str | None:
    """The first path in `folder` that git does not hold as committed (untracked, ignored,
    modified or staged), as `git status` names it; None if every file is tracked and unmodified."""
    try:
        r = subprocess.run(["git", "-C", str(repo), "status", "--porcelain=v1", "-z",
                            "--untracked-files=all", "--ignored=matching", "--", str(folder.resolve())],
                           capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise SystemExit(f"git cannot be run in '{repo}' ({e}); nothing adopted") from None
    if r.returncode != 0:
        first = (r.stderr.strip().splitlines() or ["failed"])[0]
        raise SystemExit(f"'{repo}' is not a git checkout git can read ({first}); "
                         "nothing adopted")
    entries = [e for e in r.stdout.split("\0") if e]
    return entries[0] if entries else None


def adopt_committed(folders: list[Path], repo: Path = ROOT) -> list[tuple[Path, int]]:
    """Adopt each of `folders` (and the marked folders inside it whose files are not all in their
    manifests, innermost first) -> [(folder, files recorded)]. All or nothing: a folder holding
    anything git does not hold as committed is `SystemExit` (one line) before anything is written."""
    for d in folders:
        if not d.is_dir():
            raise SystemExit(f"'{d}' is not a folder; nothing adopted")
        entry = not_committed(d, repo)
        if entry is not None:
            raise SystemExit(f"'{d}': git reports '{entry[3:]}' as "
                             f"{_status(entry[:2])}: only committed, unmodified files are adopted "
                             "(commit it or move it away); nothing adopted")
    done = []
    for d in folders:
        for f in owned_folders(d):
            if read_manifest(f) is None or first_foreign(f) is not None:
                done.append((f, adopt(f)))
    return done


def _status(xy: str) -> str:
    return {"??": "untracked", "!!": "ignored"}.get(xy, "changed or staged")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.paper.results_adopt",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="*", type=Path, metavar="DIR",
                    help="results folders (default: every one under experiments/results/ whose "
                         "files are not all in its manifests)")
    a = ap.parse_args(argv)
    targets = a.dirs or needs_adopting()
    if not targets:
        print("every results folder's files are in its manifests: nothing to adopt")
        return 0
    for folder, n in adopt_committed(targets):
        shown = os.path.relpath(folder) if folder.resolve().is_relative_to(Path.cwd()) else folder
        print(f"adopted {shown}: {n} files recorded")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, "results_adopt"))
