"""Output folders and files: ownership markers and manifests, one writer per folder, atomic
outputs, and the paths handed to libraries. The one module that writes files: everything else in
oc_jax/ and experiments/ writes through it (tests/test_architecture.py checks).

Five mechanisms, used by every command that writes (train, sweep, eval, plot, plot-options,
render) and by the experiments scripts:

- **Per-file ownership.** A folder oc-jax writes keeps `MANIFEST` (`.oc-jax.files`): one JSON
  record per line, appended, of each file written (size, sha256; `record_file`, `record_tree`).
  Files appended to as a run goes (`TrackedFile`: metrics.jsonl, logs) keep a running hash and
  an open record, renewed at each checkpoint (`mark`), so they are never rehashed per append and a
  crash leaves them provably oc-jax's up to the last checkpoint. A folder a library writes into
  (orbax's checkpoints/) is recorded as open, then file by file. Deleting or replacing acts only on
  files listed and unchanged (`file_status`, `first_foreign`, `check_owned`, `remove_owned`);
  anything else is one line naming the first such file. `adopt` records an older output folder.
  A record goes in before what it records (a temporary's content before the rename, a folder
  before its `mkdir`, an appended file's open record before it is opened), and a batch of records
  is appended whole or not at all, so a failed write (a full disk) never leaves a file of oc-jax's
  unrecorded or a record half there.
- **Paths.** `library_path` names a folder as `/proc/self/fd/<fd>`: no character a library
  misreads (orbax globs `[ ]` and splits at a backslash), and it follows the folder if renamed.

- **Ownership of folders.** Every folder oc-jax creates (run, sweep, eval, plots, a sweep's
  cells) holds `MARKER` (`.oc-jax`), a small JSON file only oc-jax writes: `{"kind", "format",
  "id"}` (a random id). `--overwrite`, and every other replace, acts only on a folder whose marker
  is valid and of an allowed kind (`folder_kind`), and whose files are all oc-jax's (above).
  Folders written before the marker existed (`legacy_kind`: recognised by their file names) still
  work for `--resume`, `eval` and `plot`, but are never replaced (remove or move them yourself).
- **One writer.** The writer of a folder holds an exclusive `fcntl.flock` on `LOCK` inside it, from
  the folder's creation to the end of the command (`FolderLock`); the file holds the writer's pid,
  and a second writer is refused with one line naming it. Readers take no lock.
- **Atomic outputs.** Files are written to a temporary sibling and renamed into place
  (`atomic_file`); a whole folder that replaces another (an evaluation) is written as a temporary
  sibling and swapped in with one `renameat2(RENAME_EXCHANGE)` (`staged_folder`). A replace cut at
  any moment leaves the old output or the new one; temporaries are removed on a signal
  (oc_jax/run/signals.py) and a stale one (`kill -9`) is removed by the next writer of that name.

A write that finds no space (`boundary.no_space`: a full disk, a quota, a file size limit) is raised
as `NoSpaceError`, naming the file by its final name and saying what is kept (`atomic_file`: the
file is as it was; `staged_folder`: the old folder is; a command that knows more says more).

`claim_folder(out, overwrite)` creates `out`: an existing oc-jax folder is, with `overwrite`,
renamed aside to the hidden sibling `.<name>.replaced-<pid>` and deleted by `Claim.commit()` once
the new contents are safe, or renamed back by `Claim.rollback()` (which removes what the claim
created). The run loop (loop.py), sweeps and `oc-jax eval` use it.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import json
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from oc_jax.boundary import no_space
from oc_jax.run import signals
from oc_jax.run.metrics import METRICS_FILE

SWEEP_FILE = "sweep.yaml"
CONFIG_FILE = "config.yaml"
EVAL_DIR = "eval"  # RUN_DIR/eval: the default evaluation folder
PLOT_DIR = "plots"  # RUN_DIR/plots: plot-options' figures
MARKER = ".oc-jax"
LOCK = ".oc-jax.lock"
MANIFEST = ".oc-jax.files"  # the files oc-jax wrote in a folder: one JSON record per line
MARKER_FORMAT = 1
KINDS = ("run", "sweep", "eval", "plots", "results")  # results: an experiments script's outputs
OUTPUT_TAG = "oc-jax output"  # embedded in the metadata of the figures oc-jax writes
_TAG_SCAN_BYTES = 1 << 22


class RunDirError(ValueError):
    """A run/sweep/output folder or file cannot be used (one line)."""


# --- a full disk ----------------------------------------------------------------------------------
class NoSpaceError(OSError):
    """A write failed for want of space (`boundary.NO_SPACE`: a full disk, a quota, a file size
    limit). `filename` names the file being written (the final name, never a temporary's); `kept`
    says, as one clause, what state the output is in now that the write failed: what is kept and
    how to go on (the error boundary prints it after "nothing was lost: "). The writer closest to
    the failure says what it knows (`atomic_file`: the file is as it was); a command that knows
    more (the run loop: which checkpoint is kept) raises a new one from it."""

    def __init__(self, code: int, path: str | Path, kept: str):
        super().__init__(code, os.strerror(code), str(path))
        self.kept = kept


def space_path(e: BaseException) -> str:
    """The file a failed write named: the outermost `NoSpaceError`'s, else the OSError's."""
    full = no_space(e)
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, NoSpaceError):
            return str(e.filename)
        e = e.__cause__ or e.__context__
    return os.fsdecode(full.filename) if full is not None and full.filename else "?"


def out_of_space(e: BaseException, kept: str, path: str | Path | None = None) -> NoSpaceError:
    """`e` (a write that failed for want of space: `boundary.no_space(e)` is not None) as a
    `NoSpaceError` saying `kept`; `path`: the file to name (default: the one `e` names)."""
    full = no_space(e)
    assert full is not None and full.errno is not None, e
    return NoSpaceError(full.errno, space_path(e) if path is None else path, kept)


# --- ownership ------------------------------------------------------------------------------------
def read_marker(path: str | Path) -> dict[str, Any] | None:
    """The folder's valid marker {"kind", "format", "id"}, or None (absent, unreadable, malformed)."""
    try:
        d = json.loads((Path(path) / MARKER).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not (isinstance(d, dict) and d.get("kind") in KINDS and d.get("format") == MARKER_FORMAT
            and isinstance(d.get("id"), str) and len(d["id"]) == 32):
        return None
    return d


def folder_kind(path: str | Path) -> str | None:
    """The kind of an oc-jax folder ('run', 'sweep', 'eval', 'plots') from its marker; None for any
    folder without a valid marker: what oc-jax may replace."""
    p = Path(path)
    if not p.is_dir() or p.is_symlink():
        return None
    m = read_marker(p)
    return m["kind"] if m else None


def legacy_kind(path: str | Path) -> str | None:
    """What a folder looks like from its file names alone ('run': config.yaml + metrics.jsonl or
    checkpoints/, 'sweep': sweep.yaml, 'eval': eval.json or trace.csv): enough to read it or
    resume it, never to replace it."""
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


def write_marker(path: str | Path, kind: str) -> str:
    """Mark `path` (a folder oc-jax created) as an oc-jax folder of `kind`; -> its random id."""
    assert kind in KINDS, kind
    mid = secrets.token_hex(16)
    _append(Path(path), [], create=True)  # the manifest first: a marked folder of this version always has one
    write_text(Path(path) / MARKER, json.dumps({"kind": kind, "format": MARKER_FORMAT, "id": mid}) + "\n")
    return mid


def owns_file(path: str | Path) -> bool:
    """Is `path` (an existing file) oc-jax's: in its folder's manifest and unchanged
    (`file_status`)?"""
    return file_status(path) is None


def check_output_file(path: str | Path, overwrite: bool, flag: str = "--out",
                      error: type[Exception] = RunDirError) -> None:
    """An output file may be written at `path`: absent, or (with `overwrite`) oc-jax's own."""
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return
    if p.is_dir():
        raise error(f"{flag} '{p}': is a folder, not a file")
    if not overwrite:
        raise error(f"{flag} '{p}': already exists: choose another {flag} or pass --overwrite")
    why = "a symbolic link" if p.is_symlink() else file_status(p)
    if why is not None:
        raise error(f"--overwrite: '{p}' is {why}: not replacing it (nothing changed), "
                    f"choose another {flag}")


def check_replaceable(out: str | Path, kinds: tuple[str, ...], what: str = "run folder",
                      flag: str = "--out", error: type[Exception] = RunDirError) -> None:
    """An existing non-empty `out` may be replaced: a marked oc-jax folder of one of `kinds` that
    no other process is writing. Else one line saying what it is and how to get past it."""
    p = Path(out)
    here = Path.cwd()
    if Path(os.path.abspath(p)) in (here, *here.parents):
        raise error(f"--overwrite: '{p}' is the current folder or holds it: it cannot be replaced "
                    f"from inside; run the command from outside it, or choose another {flag}")
    kind = folder_kind(p)
    if kind in kinds:
        holder = lock_holder(p)
        if holder is not None:
            raise error(f"{what} '{p}' is being written by process {holder}: not replacing it")
        check_owned(p, what, flag, error)
        return
    if not p.is_dir():
        raise error(f"--overwrite: '{p}' is a file, not an oc-jax {' or '.join(kinds)} folder; "
                    f"not replacing it, choose another {flag}")
    if kind is not None:
        raise error(f"--overwrite: '{p}' is an oc-jax {kind} folder, not a {' or '.join(kinds)} "
                    f"folder; not replacing it, choose another {flag}")
    old = "; it looks like one written before markers: remove it yourself to replace it" \
        if legacy_kind(p) else ""
    raise error(f"--overwrite: '{p}' is not an oc-jax {' or '.join(kinds)} folder (no {MARKER} "
                f"marker{old}); not replacing it, choose another {flag}")


# --- the manifest: which files of a folder oc-jax wrote --------------------------------------------
OWN_NAMES = (MARKER, LOCK, MANIFEST)  # a marked folder's own bookkeeping, never listed
_TEMP_NAME = re.compile(r"^\..+\.(tmp|staged|old)-\d+-[0-9a-f]{8}")  # `_tmp_sibling`'s names
_HASH_BLOCK = 1 << 20
# what a marked folder written before manifests holds (the only names replaced in one)
_LEGACY_NAMES = {"config.yaml", "metrics.jsonl", "summary.json", "reward_curve.png", "checkpoints",
                 "logs", "tb", "eval", "plots", "sweep.yaml", "cells.csv", "curves.png", "cells",
                 "eval.json", "returns.csv", "trace.csv", "physics.npz"}
_LEGACY_SUFFIXES = (".gif", ".mp4", ".png", ".pdf", ".svg")  # figures and renders


class ForeignFileError(RunDirError):
    """A file oc-jax would delete or replace is not one it wrote, or changed since (one line)."""


def manifest_root(path: str | Path) -> Path:
    """The folder whose manifest records file `path`: its nearest ancestor holding `MARKER` (an
    oc-jax folder), else its own parent (a folder of the user's that got an oc-jax output)."""
    parent = Path(os.path.abspath(path)).parent
    for d in (parent, *parent.parents):
        if os.path.lexists(d / MARKER):
            return d
    return parent


def _marked_root(folder: Path) -> Path | None:
    """The nearest folder at or above `folder` that holds `MARKER`, or None."""
    f = Path(os.path.abspath(folder))
    return next((d for d in (f, *f.parents) if os.path.lexists(d / MARKER)), None)


def read_manifest(root: str | Path) -> dict[str, dict[str, Any]] | None:
    """The records of `root`'s manifest, {relative posix path: latest record}, or None if it has
    none. A record: {"p", "n": size, "h": sha256} of a closed file; "o": 1 a file being appended to
    (its first "n" bytes hash to "h"), or with "d": 1 a folder being written (all in it is ours);
    "d": 1 alone a folder; "gone": 1 a file oc-jax removed. Lines that do not parse (a write cut
    by `kill -9`) are skipped."""
    try:
        text = (Path(root) / MANIFEST).read_bytes().decode("utf-8", "replace")
    except FileNotFoundError:
        return None
    except OSError as e:
        raise RunDirError(f"'{Path(root) / MANIFEST}': cannot be read ({e.strerror})") from None
    out: dict[str, dict[str, Any]] = {}
    for line in text.split("\n"):
        try:
            r = json.loads(line) if line.strip() else None
        except ValueError:
            continue
        if isinstance(r, dict) and isinstance(r.get("p"), str):
            out[r["p"]] = r
    return out


def _append(root: Path, records: list[dict[str, Any]], create: bool = False) -> None:
    """Append `records` to `root`'s manifest, all of them or none: appenders take turns (an
    `fcntl.flock` of the manifest), and a batch that fails part-way (a full disk) is cut off again,
    so no record is half there and none is there without the rest (each batch also starts on a
    fresh line, so one cut by a kill spoils no other record). A
    folder written before manifests (marked, or a run or sweep by its names) gets none: it keeps
    the rules it had (`file_status`), unless `create` (a folder oc-jax has just made)."""
    if not create and not os.path.lexists(root / MANIFEST) and (
            os.path.lexists(root / MARKER) or legacy_kind(root) is not None):
        return
    data = ("\n" + "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in records)).encode()
    path = root / MANIFEST
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # appenders one at a time, so a failed batch can be cut off
        end = os.fstat(fd).st_size
        try:
            done = 0
            while done < len(data):  # a full disk writes part of it, then fails
                n = os.pwrite(fd, data[done:], end + done)
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                done += n
        except BaseException as e:  # a full disk, or a signal's exit part-way
            with contextlib.suppress(OSError):
                os.ftruncate(fd, end)  # all of the batch or none of it
            if isinstance(e, OSError):
                raise OSError(e.errno, e.strerror, _shown(path)) from None
            raise
    finally:
        os.close(fd)


def _shown(path: Path) -> str:
    """`path` as a line shows it: relative to the current folder when inside it."""
    a = os.path.abspath(path)
    here = os.getcwd()
    return os.path.relpath(a, here) if a.startswith(here + os.sep) else a


def _rel(path: str | Path, root: Path) -> str:
    return Path(os.path.relpath(os.path.abspath(path), os.path.abspath(root))).as_posix()


def digest(path: str | Path, size: int | None = None) -> str:
    """sha256 of file `path` (of its first `size` bytes if given)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        left = size
        while left is None or left > 0:
            b = f.read(_HASH_BLOCK if left is None else min(_HASH_BLOCK, left))
            if not b:
                break
            h.update(b)
            if left is not None:
                left -= len(b)
    return h.hexdigest()


def record_file(path: str | Path, root: Path | None = None, content: str | Path | None = None) -> None:
    """Record file `path` (just written, closed) in its folder's manifest: size and hash (of file
    `content` if given: a temporary about to be renamed to `path`)."""
    p = Path(path)
    if p.name in OWN_NAMES:
        return
    root = manifest_root(p) if root is None else root
    c = p if content is None else Path(content)
    _append(root, [{"p": _rel(p, root), "n": c.stat().st_size, "h": digest(c)}])


def record_tree(path: str | Path, root: Path | None = None) -> None:
    """Record folder `path` and every file and folder under it (written, closed), e.g. a
    checkpoint the checkpoint library just wrote."""
    p = Path(path)
    root = _marked_root(p) if root is None else root
    if root is None:  # not inside an oc-jax folder: nothing keeps a record of it
        return
    recs = [{"p": _rel(p, root), "d": 1}]
    for d, dirs, files in os.walk(p):
        dirs.sort()
        recs += [{"p": _rel(Path(d) / n, root), "d": 1} for n in dirs]
        for n in sorted(files):
            f = Path(d) / n
            recs.append({"p": _rel(f, root), "n": f.stat().st_size, "h": digest(f)})
    _append(root, recs)


def make_folder(path: str | Path, root: Path) -> None:
    """Create folder `path` (and its missing parents) inside marked folder `root`, each recorded in
    `root`'s manifest first, so that no folder of ours is ever there unrecorded (an empty folder
    oc-jax did not make is never deleted)."""
    p, top = Path(os.path.abspath(path)), Path(os.path.abspath(root))
    new = [q for q in (p, *p.parents) if q.is_relative_to(top) and q != top and not q.exists()]
    if new:
        _append(root, [{"p": _rel(q, root), "d": 1} for q in reversed(new)])
    p.mkdir(parents=True, exist_ok=True)


def record_open_folder(path: str | Path, root: Path | None = None, closed: bool = False) -> None:
    """Record folder `path` as being written by oc-jax through a library (all in it is ours until
    a later record with `closed`, after `record_tree` of what it wrote)."""
    p = Path(path)
    root = _marked_root(p) if root is None else root
    if root is None:
        return
    _append(root, [{"p": _rel(p, root), "d": 1} if closed else {"p": _rel(p, root), "d": 1, "o": 1}])


def _matches(p: Path, rec: dict[str, Any]) -> bool:
    """File `p` is what `rec` recorded: the same size and hash (an open record: at least its
    size, and its first bytes hash the same)."""
    try:
        st = os.lstat(p)
        if not os.path.isfile(p) or os.path.islink(p) or rec.get("d") or rec.get("gone"):
            return False
        n = int(rec["n"])
        if (st.st_size < n) if rec.get("o") else (st.st_size != n):
            return False
        return digest(p, n if rec.get("o") else None) == rec["h"]
    except (OSError, KeyError, TypeError, ValueError):
        return False


def _covered(rel: str, records: dict[str, dict[str, Any]]) -> bool:
    """`rel` lies in a folder recorded as being written (an open folder record)."""
    parts = rel.split("/")
    return any((r := records.get("/".join(parts[:i]))) is not None and r.get("d") and r.get("o")
               for i in range(1, len(parts)))


def file_status(path: str | Path) -> str | None:
    """None if file `path` is oc-jax's own (in its folder's manifest and unchanged), else why not:
    'not in the manifest' or 'changed since oc-jax wrote it'. A folder with no manifest follows
    the rules from before manifests: a file in a marked folder, in a run or sweep folder written
    before markers, or carrying `OUTPUT_TAG` is oc-jax's."""
    p = Path(path)
    root = manifest_root(p)
    records = read_manifest(root)
    if records is None:
        if os.path.lexists(root / MARKER) or legacy_kind(root) in ("run", "sweep"):
            return None
        try:
            with open(p, "rb") as f:
                if OUTPUT_TAG.encode() in f.read(_TAG_SCAN_BYTES):
                    return None
        except OSError:
            return "not readable"
        return (f"not written by oc-jax (no {MANIFEST} in '{root}' and no oc-jax tag; if oc-jax "
                "wrote it before manifests, record the folder: python -c \"from "
                f"oc_jax.run.folders import adopt; adopt('{root}')\")")
    rel = _rel(p, root)
    if _covered(rel, records) or (p.parent == root and _TEMP_NAME.match(p.name)):
        return None
    rec = records.get(rel)
    if rec is None or rec.get("gone") or rec.get("d"):
        return f"not written by oc-jax (not in '{root / MANIFEST}')"
    return None if _matches(p, rec) else "changed since oc-jax wrote it"


def first_foreign(folder: str | Path, only: tuple[str, ...] | None = None) -> tuple[Path, str] | None:
    """The first thing (sorted walk) in marked folder `folder` that oc-jax did not write or that
    changed since, with why; None if every file in it (and in the marked folders inside it) is
    in its manifest and unchanged. A marked folder written before manifests: only the names
    oc-jax writes count as its own. `only`: look at these top-level names alone."""
    root = Path(folder)
    records = read_manifest(root)
    if records is None:
        for c in sorted(os.listdir(root)):
            if only is not None and c not in only:
                continue
            if c not in OWN_NAMES and c not in _LEGACY_NAMES and not _TEMP_NAME.match(c) \
                    and not c.endswith(_LEGACY_SUFFIXES):
                return root / c, f"not written by oc-jax (a folder from before {MANIFEST})"
        return None

    def walk(d: Path, rel: str) -> tuple[Path, str] | None:
        for name in sorted(os.listdir(d)):
            q, r = d / name, f"{rel}{name}"
            if (not rel and (name in OWN_NAMES or (only is not None and name not in only))) \
                    or _TEMP_NAME.match(name) or _covered(r, records):
                continue
            if os.path.isdir(q) and not os.path.islink(q):
                if os.path.lexists(q / MARKER):
                    found = first_foreign(q)
                elif not os.listdir(q) and not (records.get(r) or {}).get("d"):
                    found = (q, "an empty folder oc-jax did not make")
                else:
                    found = walk(q, r + "/")
                if found:
                    return found
                continue
            rec = records.get(r)
            if rec is None or rec.get("gone") or rec.get("d"):
                return q, f"not written by oc-jax (not in '{root / MANIFEST}')"
            if not _matches(q, rec):
                return q, "changed since oc-jax wrote it"
        return None

    return walk(root, "")


def check_owned(folder: str | Path, what: str = "run folder", flag: str = "--out",
                error: type[Exception] = ForeignFileError, action: str = "replacing") -> None:
    """Every file in marked folder `folder` is oc-jax's and unchanged (`first_foreign`), else one
    line naming the first that is not: nothing is changed."""
    found = first_foreign(folder)
    if found is not None:
        q, why = found
        raise error(f"{flag}: '{q}' is {why}: not {action} {what} '{folder}' (nothing changed); "
                    f"move it out of the folder, or choose another {flag}")


RESUMED = ("metrics.jsonl", "checkpoints", "logs", "tb")  # what `--resume` rewrites in a run folder


def check_resumable(run_dir: str | Path, error: type[Exception] = ForeignFileError) -> None:
    """The files `--resume` rewrites or deletes in `run_dir` (metrics.jsonl, checkpoints, logs) are
    oc-jax's and unchanged, else one line naming the first that is not (a folder written before
    manifests: nothing to check). Other files in the folder are left alone and not looked at."""
    p = Path(run_dir)
    if read_manifest(p) is None:
        return
    found = first_foreign(p, only=RESUMED)
    if found is not None:
        q, why = found
        raise error(f"--resume: '{q}' is {why}: not resuming '{p}' (nothing changed); put the "
                    "file back as oc-jax wrote it, or start the run again elsewhere")


def check_file_owned(path: str | Path, flag: str = "--out", error: type[Exception] = ForeignFileError,
                     action: str = "replacing") -> None:
    """Existing file `path` may be replaced or deleted by oc-jax (`file_status`), else one line."""
    p = Path(path)
    if not os.path.lexists(p):
        return
    if os.path.isdir(p) and not os.path.islink(p):
        raise error(f"{flag} '{p}': is a folder, not a file")
    why = file_status(p)
    if why is not None:
        raise error(f"{flag + ': ' if flag else ''}'{p}' is {why}: not {action} it (nothing "
                    f"changed); move it away{', or choose another ' + flag if flag else ''}")


def remove_owned(folder: str | Path) -> Path | None:
    """Delete marked folder `folder` file by file: only files oc-jax wrote that are unchanged
    (`first_foreign`'s rules; marked folders inside by their own manifests), and the folders left
    empty; its marker goes last. -> the first thing kept (None: the folder is gone)."""
    root = Path(folder)
    try:
        records = read_manifest(root)
    except RunDirError:
        return root
    kept: list[Path] = []

    def is_ours(q: Path, r: str, top: bool) -> bool:
        if _TEMP_NAME.match(q.name):
            return True
        if records is None:  # a marked folder from before manifests: the names oc-jax writes
            return not top or q.name in _LEGACY_NAMES or q.name.endswith(_LEGACY_SUFFIXES)
        return _covered(r, records) or (r in records and _matches(q, records[r]))

    def walk(d: Path, rel: str) -> None:
        for name in sorted(os.listdir(d)):
            q, r, top = d / name, f"{rel}{name}", not rel
            if top and name in OWN_NAMES:
                continue
            if os.path.isdir(q) and not os.path.islink(q):
                if os.path.lexists(q / MARKER):
                    if remove_owned(q) is not None:
                        kept.append(q)
                elif records is None and top and name not in _LEGACY_NAMES:
                    kept.append(q)
                else:
                    made = records is None or bool(os.listdir(q)) or (records.get(r) or {}).get("d")
                    walk(q, r + "/")
                    if not made:  # an empty folder oc-jax did not make
                        kept.append(q)
                        continue
                    try:
                        q.rmdir()
                    except OSError:
                        kept.append(q)
            elif is_ours(q, r, top):
                with contextlib.suppress(FileNotFoundError):
                    q.unlink()
            else:
                kept.append(q)

    try:
        walk(root, "")
        if kept:
            return kept[0]
        for n in (MANIFEST, LOCK, MARKER):  # the marker last: a cut leaves a marked folder
            with contextlib.suppress(FileNotFoundError):
                (root / n).unlink()
        root.rmdir()
    except OSError:
        return root
    return None


# --- paths every library can take ------------------------------------------------------------------
_MISREAD = re.compile(r"[\[\]*?\\]")  # glob characters and the backslash (orbax, etils, tensorstore)


@contextlib.contextmanager
def library_path(path: str | Path, error: type[Exception] = RunDirError) -> Iterator[Path]:
    """Existing folder `path` under a name no library misreads: `/proc/self/fd/<fd>` of a descriptor
    of it, held for the block (no glob character, no backslash, whatever `path` holds; it names the
    folder it was opened on even if that is renamed meanwhile, so a library never recreates the
    old path). Where /proc is absent, the plain absolute path, refused if it holds [ ] * ? or \\."""
    p = Path(path)
    if not os.path.isdir("/proc/self/fd"):
        if _MISREAD.search(os.path.abspath(p)):
            raise error(f"'{p}': the checkpoint library cannot take a path holding [ ] * ? or \\ "
                        "here (no /proc); choose another name")
        yield Path(os.path.abspath(p))
        return
    try:
        fd = os.open(p, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(p)) from None
    try:
        yield Path(f"/proc/self/fd/{fd}")
    finally:
        os.close(fd)


# --- one writer -----------------------------------------------------------------------------------
def lock_holder(path: str | Path) -> int | str | None:
    """The pid of the process writing folder `path` ('unknown' if it has not written it yet), or
    None if no process holds its lock."""
    lock = Path(path) / LOCK
    if not lock.is_file():
        return None
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return _read_pid(fd)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int | str:
    try:
        return int(os.pread(fd, 32, 0).decode().strip())
    except (OSError, ValueError):
        return "unknown"


def check_not_locked(path: str | Path, what: str = "run folder",
                     error: type[Exception] = RunDirError) -> None:
    """No other process is writing folder `path` (else one line naming its pid)."""
    holder = lock_holder(path) if Path(path).is_dir() else None
    if holder is not None:
        raise error(f"{what} '{path}' is being written by process {holder}: wait for it to finish, "
                    "or choose another folder")


class FolderLock:
    """The exclusive writer's lock of a folder (`fcntl.flock` on `LOCK` inside it, holding the pid);
    `release()` (idempotent) or the process's exit frees it."""

    def __init__(self, path: str | Path, what: str = "run folder", error: type[Exception] = RunDirError,
                 record: bool = True):
        self.path = Path(path)
        try:
            self._fd: int | None = os.open(self.path / LOCK, os.O_RDWR | (os.O_CREAT if record else 0),
                                           0o644)
        except OSError as e:
            raise error(f"{what} '{self.path}': cannot be locked ({e.strerror})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _read_pid(self._fd)
            os.close(self._fd)
            self._fd = None
            raise error(f"{what} '{self.path}' is being written by process {holder}: wait for it "
                        "to finish, or choose another folder") from None
        if record:  # else (a folder being replaced) its bytes stay as they are
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
                os.close(self._fd)
            self._fd = None


@contextlib.contextmanager
def exclusive_lock(path: str | Path) -> Iterator[int]:
    """Hold an exclusive `fcntl.flock` on lock file `path` (created empty if absent; its bytes
    are never written) for the block, waiting for another holder; -> the descriptor."""
    fd = os.open(path, os.O_RDONLY | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield fd
    finally:
        os.close(fd)


# --- atomic outputs -------------------------------------------------------------------------------
def _tmp_sibling(path: Path, tag: str) -> Path:
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            p.unlink()


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling of `path` (same suffix) to write; on success it is renamed over
    `path` in one step and recorded in its folder's manifest (`record_file`), on any failure or
    signal it is removed. An existing `path` must be oc-jax's own (`file_status`), else
    `ForeignFileError` before anything is written (callers check earlier too, in one line)."""
    p = Path(path)
    if p.name not in OWN_NAMES:
        check_file_owned(p, flag="")
    existed = os.path.lexists(p)
    tmp = _tmp_sibling(p, "tmp")
    with signals.cleanup_on_signal(lambda: _remove(tmp)):
        try:
            yield tmp
            with signals.deferred():
                record_file(p, content=tmp)  # the record first: no file of ours is in place unrecorded
                try:
                    os.replace(tmp, p)
                except OSError:
                    _unrecord(p, existed)
                    raise
        except OSError as e:
            _remove(tmp)
            kept = f"'{p}' is as it was" if existed else f"'{p}' was not written"
            raise _naming(e, p, kept, {tmp: p}) from None
        except BaseException:
            _remove(tmp)
            raise


def _unrecord(p: Path, existed: bool) -> None:
    """A rename after its record failed: the record of what `p` still holds (an existing `p` was
    oc-jax's: `atomic_file` checked), best effort."""
    with contextlib.suppress(OSError):
        if existed:
            record_file(p)
        else:
            root = manifest_root(p)
            _append(root, [{"p": _rel(p, root), "gone": 1}])


def _naming(e: OSError, path: Path, kept: str | None = None,
            renamed: dict[Path, Path] | None = None) -> OSError:
    """`e`, naming `path` where it names no file (a library writing through a file object, e.g.
    matplotlib's savefig) and a file under a temporary by its final name (`renamed`: {temporary:
    final}); a write that failed for want of space becomes a `NoSpaceError` saying `kept` (None:
    what an inner writer said, if any)."""
    name = os.fsdecode(e.filename) if e.filename else str(path)
    for tmp, final in (renamed or {}).items():
        if name == str(tmp) or name.startswith(f"{tmp}{os.sep}"):
            name = str(final) + name[len(str(tmp)):]
    if no_space(e) is not None and (kept is not None or isinstance(e, NoSpaceError)):
        return out_of_space(e, kept if kept is not None else getattr(e, "kept", ""), name)
    if e.filename and name == os.fsdecode(e.filename):
        return e
    return OSError(e.errno, e.strerror or str(e), name)


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically (temporary sibling, then rename), recorded in the manifest."""
    with atomic_file(path) as tmp:
        tmp.write_text(text)


def rewrite_tracked(path: str | Path, text: str) -> None:
    """Rewrite `path`, a file under version control that a tool edits in place (the generated
    tables of a doc, a shipped config), atomically. Not an output: its history is its record, so
    it is neither checked against nor added to a manifest. Use for nothing else."""
    p = Path(path)
    tmp = _tmp_sibling(p, "tmp")
    with signals.cleanup_on_signal(lambda: _remove(tmp)):
        try:
            tmp.write_text(text)
            with signals.deferred():
                os.replace(tmp, p)
        except BaseException:
            _remove(tmp)
            raise


def write_bytes(path: str | Path, data: bytes) -> None:
    """`write_text` for bytes."""
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)


@contextlib.contextmanager
def open_output(path: str | Path, binary: bool = False, newline: str | None = None) -> Iterator[IO[Any]]:
    """A file object writing `path` atomically (`atomic_file`): closed, renamed into place and
    recorded when the block ends; nothing at `path` changes if it fails."""
    with atomic_file(path) as tmp, open(tmp, "wb" if binary else "w", newline=newline) as f:
        yield f


def save_npz(path: str | Path, compressed: bool = False, **arrays: Any) -> None:
    """`numpy.savez` (`compressed`: `savez_compressed`) of `arrays` to `path` (.npz), atomically."""
    import numpy as np  # start-up: numpy is loaded by every caller already; kept off this module's imports

    with atomic_file(path) as tmp:
        (np.savez_compressed if compressed else np.savez)(tmp, **arrays)


def save_figure(fig: Any, path: str | Path, **savefig: Any) -> Path:
    """matplotlib's `fig.savefig(path, **savefig)`, atomically (`atomic_file`); -> `path`."""
    with atomic_file(path) as tmp:
        fig.savefig(tmp, **savefig)
    return Path(path)


class TrackedFile:
    """A text file oc-jax appends to as it goes (metrics.jsonl, a log), kept provably its own
    without rehashing it: the running sha256 of what it holds is kept in memory. Its manifest
    record is open (the file may have grown past it) from opening to `close()`, and `mark()` (at
    each checkpoint) records the size and hash of everything written so far; `close()` records
    the final ones. An existing file is appended to (`append=True`: hashed once, here) or
    replaced (`append=False`); either way it must be oc-jax's own (`ForeignFileError`)."""

    def __init__(self, path: str | Path, append: bool = True):
        self.path = Path(path)
        check_file_owned(self.path, flag="")
        self._root = manifest_root(self.path)
        self._rel = _rel(self.path, self._root)
        self._hash = hashlib.sha256()
        self._size = 0
        if append and self.path.is_file():
            with open(self.path, "rb") as f:
                while b := f.read(_HASH_BLOCK):
                    self._hash.update(b)
                    self._size += len(b)
        self._broken = False
        self._record(True)  # before the file is opened (created): it is never there unrecorded
        self._f = open(self.path, "ab" if append else "wb")  # noqa: SIM115 - closed by close()

    def write(self, text: str) -> None:
        b = text.encode()
        try:
            self._f.write(b)
        except BaseException as e:
            self._broken = True  # how much reached the file is unknown: the last mark stands
            if isinstance(e, OSError):
                raise _naming(e, self.path) from None
            raise
        self._hash.update(b)
        self._size += len(b)

    def flush(self) -> None:
        try:
            self._f.flush()
        except BaseException as e:
            self._broken = True
            if isinstance(e, OSError):
                raise _naming(e, self.path) from None
            raise

    def _record(self, open_: bool) -> None:
        rec = {"p": self._rel, "n": self._size, "h": self._hash.copy().hexdigest()}
        _append(self._root, [{**rec, "o": 1} if open_ else rec])

    def mark(self) -> None:
        """Record what the file holds now (it stays open: it may grow past this); closed: nothing."""
        if self._f.closed:
            return
        self.flush()
        if not self._broken:
            self._record(True)

    def close(self, final: bool = True) -> None:
        """Close the file and record it: as finished (`final`), or as still open (it will be
        appended to again: an interrupted run's metrics.jsonl, which its resume continues)."""
        if self._f.closed:
            return
        try:
            self._f.close()
        except OSError:
            self._broken = True
        if not self._broken:
            with contextlib.suppress(OSError):
                self._record(not final)

    def __enter__(self) -> TrackedFile:
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        self.close(final=kind is None)


def remove_tree(path: str | Path) -> None:
    """Delete `path`, a folder inside an oc-jax folder (not marked itself; e.g. a sweep's group
    checkpoints), file by file: only the files oc-jax wrote that are unchanged (`file_status`),
    then the folders left empty; anything else stays."""
    p = Path(path)
    if not p.is_dir() or p.is_symlink():
        return
    for d, _, files in os.walk(p, topdown=False):
        for n in files:
            f = Path(d) / n
            if file_status(f) is None:
                with contextlib.suppress(FileNotFoundError):
                    f.unlink()
        with contextlib.suppress(OSError):
            Path(d).rmdir()


def adopt(folder: str | Path) -> int:
    """Record the files now in `folder` as oc-jax's own (marking it as a "results" folder if it
    is not marked): for output folders that oc-jax or an experiments script wrote before
    manifests existed, so they can be written again; marked folders inside it keep their own
    rules. Whoever calls it vouches for what is there. -> how many files were recorded."""
    root = Path(folder)
    if not os.path.lexists(root / MARKER):
        write_marker(root, "results")
    elif read_manifest(root) is None:
        _append(root, [], create=True)
    recs: list[dict[str, Any]] = []
    for d, dirs, files in os.walk(root):
        dirs[:] = sorted(n for n in dirs if not os.path.lexists(Path(d) / n / MARKER))
        for n in sorted(files):
            f = Path(d) / n
            if (Path(d) == root and n in OWN_NAMES) or f.is_symlink():
                continue
            recs.append({"p": _rel(f, root), "n": f.stat().st_size, "h": digest(f)})
    _append(root, recs)
    return len(recs)


def check_outputs(paths: list[str | Path], error: type[Exception] = ForeignFileError) -> None:
    """Before a command writes `paths`: each is absent or oc-jax's own and unchanged
    (`file_status`), else one line naming the first that is not; nothing is written."""
    for p in paths:
        check_file_owned(p, flag="", error=error)


def clear_folder(folder: str | Path, what: str = "run folder", error: type[Exception] = ForeignFileError
                 ) -> None:
    """Delete marked folder `folder` to write it again (a sweep cell rerun from scratch): only if
    every file in it is oc-jax's own and unchanged (`check_owned`), else one line, nothing changed."""
    p = Path(folder)
    if not os.path.lexists(p):
        return
    check_owned(p, what, "folder", error, action="rerunning")
    kept = remove_owned(p)
    if kept is not None:
        raise error(f"{what} '{p}': '{kept}' could not be removed; nothing else was changed")


def _exchange(a: Path, b: Path) -> bool:
    """Swap `a` and `b` in one step (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(a))


def remove_stale(path: str | Path) -> None:
    """Remove temporaries of `path` left by a killed writer (marked, no lock held)."""
    p = Path(path)
    with contextlib.suppress(OSError):
        for q in p.parent.glob(f".{p.name}.staged-*"):
            if folder_kind(q) is not None and lock_holder(q) is None:
                remove_owned(q)


@contextlib.contextmanager
def staged_folder(out: str | Path, kind: str, overwrite: bool, what: str = "evaluation folder",
                  error: type[Exception] = RunDirError) -> Iterator[Path]:
    """Yield a new marked, locked temporary folder beside `out`; when the block succeeds it takes
    `out`'s place in one atomic step (an existing `out` must be a marked `kind` folder and needs
    `overwrite`; the old one is then deleted). On failure or a signal only the temporary goes."""
    p = Path(out)
    had = p.exists() and (not p.is_dir() or any(p.iterdir()))
    kept = f"the {what} '{p}' is as it was" if had else f"no {what} was made"
    if had:
        if not overwrite:
            raise error(f"{what} '{p}' already exists and is not empty: pass --out for another one "
                        "or --overwrite")
        check_replaceable(p, (kind,), what, error=error)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        remove_stale(p)
        tmp = _tmp_sibling(p, "staged")
        tmp.mkdir()
    except OSError as e:
        if no_space(e) is not None:
            raise out_of_space(e, kept, p) from None
        raise error(f"{what} '{p}': cannot be created ({e.strerror})") from None
    lock = None
    with signals.cleanup_on_signal(lambda: _remove(tmp)):
        try:
            lock = FolderLock(tmp, what, error)
            write_marker(tmp, kind)
            yield tmp
            with signals.deferred():
                if p.exists() and not (p.is_dir() and not any(p.iterdir())):
                    check_replaceable(p, (kind,), what, error=error)
                    if _exchange(tmp, p):
                        remove_owned(tmp)  # now the old folder
                    else:
                        old = _tmp_sibling(p, "old")
                        os.rename(p, old)
                        os.rename(tmp, p)
                        remove_owned(old)
                else:
                    if p.is_dir():
                        p.rmdir()
                    os.rename(tmp, p)
        except OSError as e:  # e.g. a full disk while the block wrote into the temporary
            _remove(tmp)
            raise _naming(e, p, kept if no_space(e) is not None else None, {tmp: p}) from None
        except BaseException:
            _remove(tmp)
            raise
        finally:
            if lock is not None:
                lock.release()


# --- claiming a folder to write -------------------------------------------------------------------
class Claim:
    """A folder this command writes into, locked (`lock`) until `release()`: `commit()` once the
    new contents are safe (deletes the replaced folder), `rollback()` otherwise (removes what this
    command created, renames the replaced folder back). All idempotent."""

    def __init__(self, path: Path, created: Path | None, aside: Path | None, lock: FolderLock | None,
                 aside_lock: FolderLock | None = None):
        self.path, self._created, self.aside = path, created, aside
        self.lock, self._aside_lock = lock, aside_lock
        self.done = False
        self.committed = False  # `commit()` ran: the new contents stay whatever comes
        self._identity = identity(path)

    def still_there(self) -> bool:
        """The claimed folder is still the one this command created (not deleted, not replaced)."""
        return self._identity is not None and identity(self.path) == self._identity

    def abandon(self) -> None:
        """The claimed folder was deleted or replaced under this command: nothing of it is left
        to commit or roll back."""
        self.done = True

    def commit(self) -> None:
        if self.done:
            return
        self.done = self.committed = True
        with signals.deferred():
            if self.aside is not None:
                self._release_aside()
                remove_owned(self.aside)  # what oc-jax wrote; anything else stays, hidden there

    def rollback(self) -> None:
        if self.done:
            return
        self.done = True
        with signals.deferred():
            if self.still_there():
                if self.lock is not None:
                    self.lock.release()
                if remove_owned(self.path) is None:
                    if self._created is None:  # an empty folder that existed: empty again
                        with contextlib.suppress(OSError):
                            self.path.mkdir()
                    else:  # and the parents this command created
                        with contextlib.suppress(OSError):
                            for q in self.path.parents:
                                if not q.is_relative_to(self._created):
                                    break
                                q.rmdir()
            if self.aside is not None:
                self._release_aside()
                if not self.path.exists():
                    os.rename(self.aside, self.path)
            self.release()

    def _release_aside(self) -> None:
        if self._aside_lock is not None:
            self._aside_lock.release()
            self._aside_lock = None

    def release(self) -> None:
        """Free the writer's lock (the command is done with the folder)."""
        if self.lock is not None:
            self.lock.release()


def identity(p: str | Path) -> tuple[int, int] | None:
    """(device, inode) of `p`, or None if it is gone: the same folder, even if renamed."""
    try:
        st = os.stat(p)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def claim_folder(out_dir: str | Path, overwrite: bool = False, kinds: tuple[str, ...] = ("run", "sweep"),
                 what: str = "run folder", hint: str = "choose another --out or pass --overwrite",
                 error: type[Exception] = RunDirError, kind: str = "run") -> Claim:
    """Create `out_dir` (an existing empty folder is used as is), mark it as `kind` and lock it.
    An existing non-empty one is refused unless `overwrite` and it is a marked oc-jax folder of one of
    `kinds` that no process is writing; it is then renamed to the hidden sibling
    `.<name>.replaced-<pid>` until the claim is committed or rolled back."""
    out = Path(out_dir)
    aside = aside_lock = None
    if out.is_symlink() or (out.exists() and (not out.is_dir() or any(out.iterdir()))):
        check_not_locked(out, what, error)
        if not overwrite:
            raise error(f"{what} '{out}' already exists and is not empty: {hint}")
        check_replaceable(out, kinds, what, error=error)
        aside = out.with_name(f".{out.name}.replaced-{os.getpid()}")
        if aside.exists():
            raise error(f"--overwrite: '{aside}' is in the way; remove it or choose another --out")
        if (out / LOCK).is_file():  # no other writer while it is replaced
            aside_lock = FolderLock(out, what, error, record=False)
        with signals.deferred():
            os.rename(out, aside)
    created = None
    if not out.exists():
        created = out
        while not created.parent.exists():
            created = created.parent
    lock = None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            out.mkdir()
        except FileExistsError:  # a concurrent creator, or an existing empty folder
            created = None
            if not out.is_dir() or out.is_symlink():
                raise error(f"{what} '{out}': is a file, not a folder: {hint}") from None
        check_not_locked(out, what, error)
        lock = FolderLock(out, what, error)
        if any(c.name != LOCK for c in out.iterdir()):  # filled meanwhile by another process
            raise error(f"{what} '{out}' already exists and is not empty: {hint}")
        write_marker(out, kind)
    except BaseException as e:
        if lock is not None:
            lock.release()
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        elif lock is not None and out.is_dir() and all(c.name in OWN_NAMES for c in out.iterdir()):
            for n in OWN_NAMES:
                with contextlib.suppress(OSError):
                    (out / n).unlink()
        if aside is not None:
            if aside_lock is not None:
                aside_lock.release()
            if not out.exists():
                os.rename(aside, out)
        if no_space(e) is not None:
            raise out_of_space(e, f"the {what} '{out}' is as it was" if aside is not None or created
                               is None else f"no {what} was made") from None
        if isinstance(e, OSError):
            raise error(f"{what} '{out}': cannot be created ({e.strerror})") from None
        raise
    return Claim(out, created, aside, lock, aside_lock)


def open_folder(path: str | Path, kind: str, what: str, error: type[Exception] = RunDirError) -> FolderLock:
    """A folder whose files a command regenerates (RUN_DIR/plots): created and marked if absent or
    empty, else it must be a marked `kind` folder; -> its writer's lock."""
    p = Path(path)
    made = not os.path.lexists(p)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        if no_space(e) is not None:
            raise out_of_space(e, f"no {what} was made", p) from None
        raise error(f"{what} '{p}': cannot be created ({e.strerror})") from None
    if folder_kind(p) != kind:
        if any(c.name != LOCK for c in p.iterdir()):
            check_replaceable(p, (kind,), what, error=error)
    lock = FolderLock(p, what, error)
    if folder_kind(p) != kind:
        try:
            write_marker(p, kind)
        except BaseException as e:  # no half-made folder stays (its bookkeeping would be foreign)
            lock.release()
            if made:
                for n in OWN_NAMES:
                    with contextlib.suppress(OSError):
                        (p / n).unlink()
                with contextlib.suppress(OSError):
                    p.rmdir()
            if isinstance(e, OSError) and no_space(e) is not None:
                raise out_of_space(e, f"no {what} was made" if made else
                                   f"the {what} '{p}' is as it was") from None
            raise
    return lock


def lock_existing(path: str | Path, what: str = "run folder",
                  error: type[Exception] = RunDirError) -> FolderLock:
    """The writer's lock of an existing folder this command continues (`--resume`): marked or
    written before markers."""
    return FolderLock(path, what, error)
