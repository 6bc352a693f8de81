"""SIGINT/SIGTERM for the whole command, from its first instruction: standard library only.

Two layers. `install_exit_handlers()` is the first thing `oc-jax` does (before jax, orbax or
matplotlib are imported): a signal then runs the registered cleanups (temporary files and folders
of outputs being written, folders this command claimed and has not committed), prints one line and
leaves with `os._exit(128 + signal)`: no exception is raised, so none can be swallowed by a
callback inside JAX (`_xla_gc_callback`), land in a half-initialised XLA backend (the exit-139
segfaults), or print a traceback. Inside `deferred()` (a rename sequence that must finish) a signal
waits until the block ends. `StopSignal` is the second layer, for the training loops: inside it a
signal only sets a flag, which the loop acts on at chunk boundaries (checkpoint, then exit 128 + N),
and at once during a compile (oc_jax/run/loop.py).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_cleanups: list[Callable[[], None]] = []
_deferred = [0]  # depth of `deferred()` blocks
_pending: list[int] = []  # a signal that came inside a `deferred()` block


def _exit_now(signum: int) -> None:
    for fn in reversed(list(_cleanups)):
        with contextlib.suppress(BaseException):
            fn()
    with contextlib.suppress(BaseException):
        sys.stdout.flush()
        sys.stderr.write(f"oc-jax: stopped (signal {signum})\n")
        sys.stderr.flush()
    os._exit(128 + signum)


def _handle(signum, frame) -> None:
    if _deferred[0]:
        _pending.append(signum)
        return
    _exit_now(signum)


def install_exit_handlers() -> dict[int, object]:
    """SIGINT/SIGTERM -> cleanups, one line, exit 128 + signal (main thread only; idempotent);
    -> the handlers it replaced (for `restore_handlers`)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _handle) for s in SIGNALS}


def restore_handlers(old: dict[int, object]) -> None:
    """Put back the handlers `install_exit_handlers` replaced (in-process callers of the CLI)."""
    for s, h in old.items():
        signal.signal(s, h)


@contextlib.contextmanager
def cleanup_on_signal(fn: Callable[[], None]) -> Iterator[None]:
    """Run `fn` (idempotent, e.g. remove a temporary file) if the process is stopped by a signal
    while inside the block."""
    _cleanups.append(fn)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            _cleanups.remove(fn)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block a signal must not cut (e.g. the renames of a replace): a signal meanwhile is acted on
    when the block ends."""
    _deferred[0] += 1
    try:
        yield
    finally:
        _deferred[0] -= 1
        if not _deferred[0] and _pending:
            signum = _pending.pop()
            _pending.clear()
            handler = signal.getsignal(signum)
            if handler is _handle:
                _exit_now(signum)
            elif callable(handler):
                handler(signum, None)


class StopSignal:
    """SIGINT/SIGTERM set `signum` (nothing is raised); the loop acts on it between phases and at
    chunk boundaries. Nested use is fine: the outer handlers come back on exit, and a signal seen by
    an inner one is passed on to an outer `StopSignal`."""

    def __init__(self):
        self.signum: int | None = None

    def __enter__(self) -> StopSignal:
        self._old = {}
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handle) for s in SIGNALS}
        return self

    def _handle(self, signum, frame) -> None:
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        outer = self._old.get(self.signum) if self.signum else None
        if isinstance(getattr(outer, "__self__", None), StopSignal):
            outer(self.signum, None)
