"""Output folders and files: ownership markers, one writer per folder, atomic outputs.

Three mechanisms, used by every command that writes (train, sweep, eval, plot, plot-options,
render):

- **Ownership.** Every folder oc-jax creates (run, sweep, eval, plots, a sweep's cells) holds
  `MARKER` (`.oc-jax`), a small JSON file only oc-jax writes: `{"kind", "format", "id"}` (a random
  id). `--overwrite`, and every other replace, acts only on a folder whose marker is valid and of an
  allowed kind (`folder_kind`); anything else is refused with one line and not touched. Folders
  written before the marker existed (`legacy_kind`: recognised by their file names) still work for
  `--resume`, `eval` and `plot`, but are never replaced (remove or move them yourself). A file is
  oc-jax's if it lies in a marked folder or embeds `OUTPUT_TAG` (the plots' metadata does).
- **One writer.** The writer of a folder holds an exclusive `fcntl.flock` on `LOCK` inside it, from
  the folder's creation to the end of the command (`FolderLock`); the file holds the writer's pid,
  and a second writer is refused with one line naming it. Readers take no lock.
- **Atomic outputs.** Files are written to a temporary sibling and renamed into place
  (`atomic_file`); a whole folder that replaces another (an evaluation) is written as a temporary
  sibling and swapped in with one `renameat2(RENAME_EXCHANGE)` (`staged_folder`). A replace cut at
  any moment leaves the old output or the new one; temporaries are removed on a signal
  (oc_jax/run/signals.py) and a stale one (`kill -9`) is removed by the next writer of that name.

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
import json
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from oc_jax.run import signals
from oc_jax.run.metrics import METRICS_FILE

SWEEP_FILE = "sweep.yaml"
CONFIG_FILE = "config.yaml"
EVAL_DIR = "eval"  # RUN_DIR/eval: the default evaluation folder
PLOT_DIR = "plots"  # RUN_DIR/plots: plot-options' figures
MARKER = ".oc-jax"
LOCK = ".oc-jax.lock"
MARKER_FORMAT = 1
KINDS = ("run", "sweep", "eval", "plots")
OUTPUT_TAG = "oc-jax output"  # embedded in the metadata of the figures oc-jax writes
_TAG_SCAN_BYTES = 1 << 22


class RunDirError(ValueError):
    """A run/sweep/output folder or file cannot be used (one line)."""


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
    write_text(Path(path) / MARKER, json.dumps({"kind": kind, "format": MARKER_FORMAT, "id": mid}) + "\n")
    return mid


def owns_file(path: str | Path) -> bool:
    """Is `path` (an existing file) oc-jax's: inside a marked folder, or carrying `OUTPUT_TAG`?"""
    p = Path(path)
    if folder_kind(p.parent) is not None:
        return True
    try:
        with open(p, "rb") as f:
            return OUTPUT_TAG.encode() in f.read(_TAG_SCAN_BYTES)
    except OSError:
        return False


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
    if p.is_symlink() or not owns_file(p):
        raise error(f"--overwrite: '{p}' was not written by oc-jax (no marker): not replacing it, "
                    f"choose another {flag}")


def check_replaceable(out: str | Path, kinds: tuple[str, ...], what: str = "run folder",
                      flag: str = "--out", error: type[Exception] = RunDirError) -> None:
    """An existing non-empty `out` may be replaced: a marked oc-jax folder of one of `kinds` that
    no other process is writing. Else one line saying what it is and how to get past it."""
    p = Path(out)
    kind = folder_kind(p)
    if kind in kinds:
        holder = lock_holder(p)
        if holder is not None:
            raise error(f"{what} '{p}' is being written by process {holder}: not replacing it")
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
    `path` in one step, on any failure or signal it is removed. Ownership is the caller's check
    (`check_output_file`)."""
    p = Path(path)
    tmp = _tmp_sibling(p, "tmp")
    with signals.cleanup_on_signal(lambda: _remove(tmp)):
        try:
            yield tmp
            with signals.deferred():
                os.replace(tmp, p)
        except OSError as e:
            _remove(tmp)
            raise _naming(e, p) from None
        except BaseException:
            _remove(tmp)
            raise


def _naming(e: OSError, path: Path) -> OSError:
    """`e`, naming `path` where it names no file (a library writing through a file object, e.g. a
    full disk under matplotlib's savefig)."""
    return e if e.filename else OSError(e.errno, e.strerror or str(e), str(path))


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically (temporary sibling, then rename)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text)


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
                shutil.rmtree(q, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(out: str | Path, kind: str, overwrite: bool, what: str = "evaluation folder",
                  error: type[Exception] = RunDirError) -> Iterator[Path]:
    """Yield a new marked, locked temporary folder beside `out`; when the block succeeds it takes
    `out`'s place in one atomic step (an existing `out` must be a marked `kind` folder and needs
    `overwrite`; the old one is then deleted). On failure or a signal only the temporary goes."""
    p = Path(out)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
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
                        _remove(tmp)  # now the old folder
                    else:
                        old = _tmp_sibling(p, "old")
                        os.rename(p, old)
                        os.rename(tmp, p)
                        _remove(old)
                else:
                    if p.is_dir():
                        p.rmdir()
                    os.rename(tmp, p)
        except OSError as e:  # e.g. a full disk while the block wrote into the temporary
            _remove(tmp)
            raise _naming(e, p) from None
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
        self._identity = _identity(path)

    def still_there(self) -> bool:
        """The claimed folder is still the one this command created (not deleted, not replaced)."""
        return self._identity is not None and _identity(self.path) == self._identity

    def commit(self) -> None:
        if self.done:
            return
        self.done = True
        with signals.deferred():
            if self.aside is not None:
                self._release_aside()
                shutil.rmtree(self.aside, ignore_errors=True)

    def rollback(self) -> None:
        if self.done:
            return
        self.done = True
        with signals.deferred():
            if self.still_there():
                if self._created is not None:
                    shutil.rmtree(self._created, ignore_errors=True)
                elif self.path.is_dir():  # an empty folder that existed: empty it again
                    for child in self.path.iterdir():
                        _remove(child)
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


def _identity(p: Path) -> tuple[int, int] | None:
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
        elif lock is not None and out.is_dir() and all(c.name in (LOCK, MARKER) for c in out.iterdir()):
            for n in (LOCK, MARKER):
                with contextlib.suppress(OSError):
                    (out / n).unlink()
        if aside is not None:
            if aside_lock is not None:
                aside_lock.release()
            if not out.exists():
                os.rename(aside, out)
        if isinstance(e, OSError):
            raise error(f"{what} '{out}': cannot be created ({e.strerror})") from None
        raise
    return Claim(out, created, aside, lock, aside_lock)


def open_folder(path: str | Path, kind: str, what: str, error: type[Exception] = RunDirError) -> FolderLock:
    """A folder whose files a command regenerates (RUN_DIR/plots): created and marked if absent or
    empty, else it must be a marked `kind` folder; -> its writer's lock."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise error(f"{what} '{p}': cannot be created ({e.strerror})") from None
    if folder_kind(p) != kind:
        if any(c.name != LOCK for c in p.iterdir()):
            check_replaceable(p, (kind,), what, error=error)
    lock = FolderLock(p, what, error)
    if folder_kind(p) != kind:
        write_marker(p, kind)
    return lock


def lock_existing(path: str | Path, what: str = "run folder",
                  error: type[Exception] = RunDirError) -> FolderLock:
    """The writer's lock of an existing folder this command continues (`--resume`): marked or
    written before markers."""
    return FolderLock(path, what, error)
