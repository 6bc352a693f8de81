"""Keeps known third-party noise off the terminal and lets everything else through.

Two tools, both line filters over `NOISE` (regular expressions for lines that carry no information
for an oc-jax user): `install_import_filter` wraps the import of modules that print on import
(mujoco's MJX prints "Failed to import warp / mujoco_warp" when NVIDIA warp is absent, which is the
normal case); `silenced()` is a context manager that captures file descriptors 1 and 2 (C/C++
output: pybullet's "argv[0]=" and build-time lines, logs of the checkpoint library) and Python's
`sys.stdout` / `sys.stderr` (PyFlyt's prints) for the duration of a call. On exit the captured lines
that do not match `NOISE` are written to stderr, so real errors stay visible (`drop_all=True` drops
them all: checkpoint reads, whose failure is one exception message). This module imports
only the standard library: host-env worker processes and the CLI's first lines use it.

The import filter also sends MuJoCo's log (its compiler's deprecation warnings, e.g. HalfCheetah's
"settotalmass", and its physics warnings) nowhere instead of to the terminal and to
`MUJOCO_LOG.TXT` in the user's current folder (`quiet_mujoco`, when `mujoco` is imported).

`configure_runtime()` is what the CLI and the trainers' entry points call when they start (never on
import): it installs the import filter, sets `MUJOCO_GL=disable` unless the user set `MUJOCO_GL`, and
sets one XLA:CPU flag, unless the user set it, `--xla_cpu_enable_concurrency_optimized_scheduler=false`.
`MUJOCO_GL=disable`: with it unset, `import mujoco` imports glfw, whose library search starts a
`python -c` child per candidate library; a child still running when a signal stops the command wrote
a BrokenPipeError traceback to the user's terminal after oc-jax's one line. The physics needs no
OpenGL; rendering picks its backend in a child process of its own (oc_jax/report/render.py).
With jax 0.10's CPU "concurrency-optimized" scheduler, init programs intermittently never finished
their first execution on 2-core machines (all XLA threads parked). The cause found later: batched LAPACK QRs
(the orthogonal init of vmapped seeds and stacked options) waiting on XLA:CPU's intra-op pool from
inside it; `networks.orthogonal` now runs those QRs one matrix at a time. The flag touches only the
CPU backend, changes no number, and acts only if set before jax initialises its backend.
The second XLA:CPU flag caps the instruction set XLA generates code for at AVX2 on x86-64
(`--xla_cpu_max_isa=AVX2`; `OC_JAX_CPU_ISA=native` or another cap changes it, a `--xla_cpu_max_isa`
of the user's own in XLA_FLAGS wins). Without it XLA uses the widest vectors the CPU has, and the
same run gave other last bits on an AVX-512 machine than on an AVX2 one, which training amplifies
into other returns; with it, every x86-64 CPU with AVX2 runs the same kernels (docs/guide.md,
"Reproducibility", says what was measured).
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import io
import os
import platform
import re
import sys
import tempfile
import threading
from collections.abc import Iterator

NOISE = tuple(re.compile(p) for p in (
    r"^Failed to import (mujoco_)?warp: ",  # mujoco.mjx without NVIDIA warp (always, on CPU)
    r"^argv\[0\]=",  # pybullet, on every connect (PyFlyt: every episode reset)
    r"^pybullet build time: ",  # pybullet, on import
    r"UserWarning: .*The infos returned by `(reset|step)` and the following `step` share an object",
    r"^\s+logger\.warn\($",  # the source line Python prints under a gymnasium warning
    r"^\s*$",  # blank lines and lines of cursor-movement escapes only (PyFlyt)
    r"^(\s|\x1b\[[0-9;]*[A-Za-z])*$",
))
NOISY_MODULES = ("mujoco.mjx.warp",)
_lock = threading.RLock()
_active = [False]  # inside `silenced` (guarded by _lock)


def is_noise(line: str) -> bool:
    return any(p.search(line) for p in NOISE)


def _replay(text: str) -> None:
    keep = [ln for ln in text.splitlines() if not is_noise(ln)]
    if keep:
        sys.stderr.write("\n".join(keep) + "\n")
        sys.stderr.flush()


class _QuietLoader(importlib.abc.Loader):
    def __init__(self, loader: importlib.abc.Loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                self._loader.exec_module(module)
        finally:
            _replay(buf.getvalue())
        if module.__name__ == "mujoco":
            quiet_mujoco(module)


def quiet_mujoco(mujoco) -> None:
    """MuJoCo's own warnings (a deprecated compiler attribute such as HalfCheetah's 'settotalmass',
    unstable physics) neither go to the terminal nor into MUJOCO_LOG.TXT in the user's current
    folder: MuJoCo's log goes nowhere (the commands report what matters: a non-finite state is
    exit 3). A MuJoCo without `MjLogConfig` is left as it is."""
    with contextlib.suppress(Exception):
        log = mujoco.MjLogConfig.get()
        log.logto_file = False
        log.logto_console = False
        log.set()


class _QuietFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name not in NOISY_MODULES and name != "mujoco":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path, target)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


XLA_CPU_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
ISA_FLAG = "--xla_cpu_max_isa"
ISA_VAR = "OC_JAX_CPU_ISA"  # the instruction-set cap of XLA's CPU code: AVX2 (default) or native
DEFAULT_ISA = "AVX2"
# XLA's names for its --xla_cpu_max_isa caps (x86-64), oldest first; "native" lifts the cap
ISAS = ("SSE4_2", "AVX", "AVX2", "AVX512", "AVX512_VNNI", "AVX512_BF16", "AMX", "AMX_FP16")


class IsaSettingError(ValueError):
    """`OC_JAX_CPU_ISA` set to something that is not an XLA instruction-set cap nor `native`."""


def cpu_isa_setting() -> str:
    """The XLA:CPU instruction-set cap this process asks for: `OC_JAX_CPU_ISA` (one of `ISAS` or
    `native`), default `AVX2`, or the user's own `--xla_cpu_max_isa` in XLA_FLAGS, which wins;
    `native` on a CPU that is not x86-64 (the caps are x86 names). Raises `IsaSettingError`."""
    for tok in os.environ.get("XLA_FLAGS", "").split():
        if tok.startswith(ISA_FLAG + "="):
            return tok.partition("=")[2]
    raw = os.environ.get(ISA_VAR, "").strip()
    if raw and raw.upper() not in ISAS and raw.lower() != "native":
        raise IsaSettingError(f"environment variable {ISA_VAR}: must be one of "
                              f"{', '.join(ISAS)} or native, or unset (got {raw!r})")
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return "native"
    return "native" if raw.lower() == "native" else (raw.upper() or DEFAULT_ISA)


def configure_runtime() -> None:
    """The process-wide settings of an oc-jax command (idempotent): the XLA:CPU flags in XLA_FLAGS
    (the scheduler flag and the instruction-set cap `cpu_isa_setting()`, each unless already
    there), `MUJOCO_GL=disable` (unless set) and `install_import_filter()`. A bad `OC_JAX_CPU_ISA`
    sets no cap here; the commands' pre-flight check reports it (exit 2)."""
    os.environ.setdefault("MUJOCO_GL", "disable")  # no glfw probe children (module docstring)
    flags = os.environ.get("XLA_FLAGS", "")
    if XLA_CPU_FLAG not in flags:
        flags = f"{flags} {XLA_CPU_FLAG}=false"
    try:
        isa = cpu_isa_setting()
    except IsaSettingError:
        isa = "native"
    if isa != "native" and ISA_FLAG not in flags:
        flags = f"{flags} {ISA_FLAG}={isa}"
    os.environ["XLA_FLAGS"] = flags.strip()
    install_import_filter()


def install_import_filter() -> None:
    """Import `NOISY_MODULES` with their printed noise dropped (idempotent)."""
    if not any(isinstance(f, _QuietFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietFinder())
    if "mujoco" in sys.modules:  # imported before (in-process callers)
        quiet_mujoco(sys.modules["mujoco"])


@contextlib.contextmanager
def silenced(drop_all: bool = False) -> Iterator[None]:
    """Capture fds 1 and 2 and sys.stdout/sys.stderr; on exit, pass on the lines that are not noise
    (none with `drop_all`: for library calls whose failures are reported by their exception).

    Re-entrant (an inner call inside an outer one does nothing); exceptions propagate unchanged.
    Threads writing to the terminal meanwhile are captured too and their lines passed on at exit."""
    with _lock:
        if _active[0]:
            yield
            return
        fds = []
        for fd in (1, 2):  # the process's stdout / stderr, whatever sys.stdout is bound to
            with contextlib.suppress(OSError):
                os.fstat(fd)
                fds.append(fd)
        buf = io.StringIO()
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            for s in (sys.stdout, sys.stderr):
                s.flush()
            saved = [os.dup(fd) for fd in fds]
            _active[0] = True
            try:
                for fd in fds:
                    os.dup2(tmp.fileno(), fd)
                with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                    yield
            finally:
                for s in (sys.stdout, sys.stderr):
                    with contextlib.suppress(Exception):
                        s.flush()
                for fd, old in zip(fds, saved):
                    os.dup2(old, fd)
                    os.close(old)
                _active[0] = False
                tmp.seek(0)
                if not drop_all:
                    _replay(tmp.read().decode("utf-8", "replace") + buf.getvalue())
