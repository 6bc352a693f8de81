"""The error boundary of every entry point (`oc-jax` and each `python -m experiments....` main): what
reaches the terminal when a command ends, whatever ended it. Standard library only, so it is in place
before jax, orbax or matplotlib load.

`run_main(fn, prog)` installs the SIGINT/SIGTERM handling (oc_jax/run/signals.py) and the runtime
settings (oc_jax/quiet.py), calls `fn()` and turns its end into an exit status with at most one line
on stderr, never a traceback:

- 0 and whatever `fn` returned: done; a stdout pipe closed by its reader (`oc-jax envs | head -1`)
  is also 0 and quiet, as coreutils do (the rest of stdout goes to /dev/null);
- 2: bad input, one line: every class in `BAD_INPUT` (the project's input errors), an `OSError` (the
  path and the reason: permission, a name too long, a folder gone), out of memory (host or device),
  a `SystemExit` with a message (the experiments' "folder X not found"), argparse's own exit 2;
- 1 with one line `no space left writing 'PATH' (disk full | disk quota exceeded | file size limit
  reached); nothing was lost: WHAT IS KEPT`: a write that failed for want of space (`NO_SPACE`,
  found in the exception or in what it was raised from: `no_space`). Not bad input: the same
  command succeeds once there is space. What is kept is said by the writer that knew most (an
  `oc_jax.run.folders.NoSpaceError`: the run loop names the checkpoint to resume from), else by
  the general rule that every file is written to a temporary and renamed (`NO_SPACE_KEPT`);
- 128 + N: SIGINT / SIGTERM (the handlers exit by themselves; a `KeyboardInterrupt` that reached
  here gives 130);
- 1: anything else. The line names the exception, the innermost frame of the project's code where
  it was raised and the file the full traceback was written to (a temporary file `oc-jax-crash-*.txt`
  in the system's temporary folder).

Before `fn` runs, `quiet_libraries` keeps the libraries' deprecation warnings and matplotlib's cache
warning off the terminal (oc_jax/quiet.py does the rest: MJX's warp lines, MuJoCo's log).

The error classes are looked up by module name in `sys.modules` (a module not imported cannot have
raised its error), so nothing is imported here to catch it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import sys
import tempfile
import traceback
import warnings
from collections.abc import Callable

from oc_jax.quiet import configure_runtime
from oc_jax.run.signals import install_exit_handlers, restore_handlers

# exceptions meaning bad input (exit 2), each with a one-line message: (module, class name)
BAD_INPUT = (("oc_jax.core.config", "ConfigError"), ("oc_jax.envs.registry", "UnknownEnvError"),
             ("oc_jax.envs.host_pool", "HostEnvError"), ("oc_jax.run.folders", "RunDirError"),
             ("oc_jax.run.checkpoint", "CheckpointError"), ("oc_jax.run.sweep_spec", "SweepError"),
             ("oc_jax.report.agent", "EvalError"), ("oc_jax.report.evaluate", "EvalError"),
             ("oc_jax.run.preflight", "InputError"), ("oc_jax.run.sharding", "ShardingError"))
# a write that failed for want of space: exit 1 with one line (`no_space_line`), not bad input
NO_SPACE = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
NO_SPACE_REASON = {errno.ENOSPC: "disk full", errno.EDQUOT: "disk quota exceeded",
                   errno.EFBIG: "file size limit reached"}
NO_SPACE_TOLD = (("oc_jax.run.folders", "NoSpaceError"),)  # the class that says what is kept
NO_SPACE_KEPT = ("oc-jax writes each file to a temporary and renames it into place, so the files "
                 "there before are as they were or replaced whole; free space and run the command again")
ROOTS = ("oc_jax", "experiments")  # the packages whose frames name "where" in an internal error
QUIET_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, FutureWarning)
# jax's persistent compilation cache failing to write or read an entry: one note (`quiet_libraries`)
CACHE_WARNING = re.compile(r"Error (writing|reading) persistent compilation cache entry for '[^']*': "
                           r"(.*)", re.S)


def errors(names: tuple[tuple[str, str], ...]) -> tuple[type[BaseException], ...]:
    """The classes of `names` whose module is imported."""
    return tuple(getattr(sys.modules[m], n) for m, n in names
                 if m in sys.modules and isinstance(getattr(sys.modules[m], n, None), type))


def one_line(text: object) -> str:
    """`text` on one line: newlines and runs of white space become one space."""
    return " ".join(str(text).split())


def no_space(e: BaseException | None) -> OSError | None:
    """The OSError of a write that failed for want of space (`NO_SPACE`) that `e` is, or that it
    was raised from or while handling (a wrapper's `raise ... from None` keeps it as the context),
    or None."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in NO_SPACE:
            return e
        e = e.__cause__ or e.__context__
    return None


def no_space_line(e: BaseException) -> str | None:
    """The one line of a write that failed for want of space (None: `e` is something else): the
    file, the reason, and what state the output is in, from the outermost `NoSpaceError` of `e`'s
    chain (oc_jax/run/folders.py: the writer that knew most), else the general rule."""
    full = no_space(e)
    if full is None:
        return None
    told = errors(NO_SPACE_TOLD)
    outer = e
    seen = set()
    while outer is not None and id(outer) not in seen and not isinstance(outer, told):
        seen.add(id(outer))
        outer = outer.__cause__ or outer.__context__
    said = outer if told and isinstance(outer, told) else full
    name = said.filename
    shown = f" '{os.fsdecode(name) if isinstance(name, bytes) else name}'" if name else ""
    kept = getattr(said, "kept", None) or NO_SPACE_KEPT
    return f"no space left writing{shown} ({NO_SPACE_REASON[full.errno]}); nothing was lost: {kept}"


def is_out_of_memory(e: BaseException) -> bool:
    """Host (`MemoryError`) or device (XLA's RESOURCE_EXHAUSTED) out of memory."""
    return isinstance(e, MemoryError) or (
        type(e).__name__ in ("XlaRuntimeError", "JaxRuntimeError") and "RESOURCE_EXHAUSTED" in str(e))


def where(e: BaseException) -> str:
    """'path.py:LINE in function' of the innermost frame of oc_jax/ or experiments/ in `e`'s
    traceback (else the innermost frame)."""
    frames = traceback.extract_tb(e.__traceback__)
    if not frames:
        return "?"
    ours = [f for f in frames if any(f"{os.sep}{r}{os.sep}" in f.filename for r in ROOTS)]
    f = (ours or frames)[-1]
    name = f.filename
    for r in ROOTS:
        i = name.rfind(f"{os.sep}{r}{os.sep}")
        if i >= 0:
            name = name[i + 1:]
            break
    return f"{name}:{f.lineno} in {f.name}"


def write_crash(e: BaseException, prog: str, argv: list[str] | None) -> str:
    """The full traceback of `e` (and the command line) in a new temporary file -> its path."""
    fd, path = tempfile.mkstemp(prefix=f"{prog.replace(' ', '_')}-crash-", suffix=".txt")
    with os.fdopen(fd, "w", encoding="utf-8", errors="backslashreplace") as f:
        f.write(f"{prog} {' '.join(sys.argv[1:] if argv is None else argv)!s}\n\n")
        f.write("".join(traceback.format_exception(e)))
    return path


def _quiet_stdout() -> None:
    """The reader of stdout went away: the rest of stdout (the interpreter's final flush
    included) goes to /dev/null."""
    with contextlib.suppress(Exception):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _say(prog: str, text: str) -> None:
    with contextlib.suppress(Exception):
        sys.stderr.write(f"{prog}: error: {text}\n")
        sys.stderr.flush()


def exit_status(e: BaseException, prog: str, argv: list[str] | None = None) -> int:
    """The exit status of a command that raised `e`, its one line written to stderr."""
    if isinstance(e, SystemExit):
        code = e.code
        if code is None:
            return 0
        if isinstance(code, int):
            return code
        _say(prog, one_line(code))  # raise SystemExit("message"): a refusal, one line
        return 2
    if isinstance(e, BrokenPipeError):
        _quiet_stdout()
        return 0
    if isinstance(e, KeyboardInterrupt):  # only where no handler of ours was installed
        with contextlib.suppress(Exception):
            sys.stderr.write(f"{prog}: interrupted\n")
        return 130
    full = no_space_line(e)
    if full is not None:  # before the input errors: a wrapper may hold the failed write
        _say(prog, one_line(full))
        return 1
    if isinstance(e, errors(BAD_INPUT)):
        _say(prog, one_line(e))
        return 2
    if is_out_of_memory(e):
        _say(prog, "out of memory (" + one_line(str(e).split("\n")[0])[:160] + "): use fewer seeds, "
             "envs or sweep cells, or smaller networks")
        return 2
    if isinstance(e, RecursionError):
        _say(prog, f"input nested too deeply to read ({where(e)})")
        return 2
    if isinstance(e, OSError):  # a name too long, permission, a folder gone: the path
        name = e.filename
        shown = f"'{os.fsdecode(name) if isinstance(name, bytes) else name}': " if name else ""
        _say(prog, f"{shown}{e.strerror or one_line(e)}")
        return 2
    try:
        path = write_crash(e, prog, argv)
        saved = f"full traceback in {path}"
    except Exception as w:  # noqa: BLE001 - the report must not fail
        saved = f"the traceback could not be saved ({type(w).__name__})"
    _say(prog, f"internal error: {type(e).__name__}: {one_line(e)[:200]} (at {where(e)}); {saved}")
    return 1


def run_main(fn: Callable[[], int | None], prog: str, argv: list[str] | None = None) -> int:
    """Run `fn()` inside the boundary -> its exit status (module docstring). `argv` is None for a
    real process (the handlers stay to its exit); otherwise the signal handlers in place before are
    put back on return (in-process callers, tests)."""
    old = install_exit_handlers()  # first: a signal from here on exits 128 + N, cleanly
    try:
        with warnings.catch_warnings():
            configure_runtime()  # the XLA:CPU flag and the import noise filter, before jax loads
            quiet_libraries(prog)
            code = fn()
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's final flush
        return 0 if code is None else int(code)
    except BaseException as e:  # noqa: BLE001 - the boundary: every end becomes a status
        return exit_status(e, prog, argv)
    finally:
        if argv is not None:
            restore_handlers(old)


def quiet_libraries(prog: str = "oc-jax") -> None:
    """What libraries would tell the user that is not the user's concern stays off the terminal:
    their deprecation warnings (gymnasium's "environment X is out of date", jax's and brax's API
    notices), and matplotlib's "created a temporary cache directory" warning under a HOME it
    cannot write (its cache goes to a folder of ours in the system's temporary folder instead).
    jax's warnings of a compilation cache entry it could not write or read (`--compile-cache` on
    a full disk; a partial entry left by one, which jax never replaces) are one note for them all:
    two lines each, several per command, and the command goes on without the cache."""
    for category in QUIET_WARNINGS:
        warnings.simplefilter("ignore", category)
    shown = warnings.showwarning
    noted = []

    def show(message, category, *args, **kw):  # gymnasium re-adds a filter of its own on import
        if issubclass(category, QUIET_WARNINGS):
            return
        cache = CACHE_WARNING.match(str(message))
        if cache is None:
            shown(message, category, *args, **kw)
        elif not noted:
            noted.append(True)
            with contextlib.suppress(Exception):
                sys.stderr.write(
                    f"{prog}: note: the compilation cache could not be "
                    f"{'written' if cache[1] == 'writing' else 'read'} "
                    f"({one_line(cache[2])[:120]}); the programs compile without it (an entry left "
                    "partial by a full disk or a stop stays unreadable: empty the cache folder)\n")

    warnings.showwarning = show  # put back by run_main's `warnings.catch_warnings()`
    if "MPLCONFIGDIR" not in os.environ:
        home = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
        mine = os.path.join(home, "matplotlib")
        probe = mine if os.path.isdir(mine) else home if os.path.isdir(home) else os.path.dirname(home)
        if not os.access(probe, os.W_OK | os.X_OK):
            alt = os.path.join(tempfile.gettempdir(), f"oc-jax-matplotlib-{os.getuid()}")
            with contextlib.suppress(OSError):
                os.makedirs(alt, mode=0o700, exist_ok=True)
                os.environ["MPLCONFIGDIR"] = alt
