"""What a run ran on, as summary.json records it: the CPU (model, vector extensions, the XLA
instruction-set cap in force), the accelerator, and the versions of the libraries that decide the
numbers (jax, jaxlib, mujoco, mujoco-mjx, gymnasium, numpy, Python).

XLA's CPU code, hence the last bits of every metric, depends on the instruction set it compiles for
and on the jax release; MuJoCo's and gymnasium's releases decide the physics. `record()` is read
once per process and is what every summary.json (runs, sweep cells) and the results tables name as
a run's hardware, so no table types a machine by hand.
"""

from __future__ import annotations

import functools
import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import jax

from oc_jax.quiet import ISA_FLAG, IsaSettingError, cpu_isa_setting

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "gymnasium", "numpy", "flax", "optax")


def cpu() -> dict[str, Any]:
    """{"arch", "model", "cores": the cores this process may run on (its CPU affinity, as XLA's
    thread pool counts them; `taskset` lowers it), "vector": the widest vector extension the CPU
    has (avx512, avx2, ... or "" off x86), "xla_max_isa": the cap XLA's CPU code runs under
    ("native": none)}."""
    model, flags = "", set()  # not platform.processor(): on Linux it starts a `uname -p` child
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and not model:
                model = " ".join(value.split())
            elif key.strip() in ("flags", "Features") and not flags:
                flags = set(value.split())
            if model and flags:
                break
    except OSError:
        pass
    vector = next((v for v in ("avx512f", "avx2", "avx", "sse4_2", "asimd") if v in flags), "")
    flag = next((t.partition("=")[2] for t in os.environ.get("XLA_FLAGS", "").split()
                 if t.startswith(ISA_FLAG + "=")), None)
    try:
        isa = flag or cpu_isa_setting()
    except IsaSettingError:
        isa = "native"
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # no affinity call off Linux
        cores = os.cpu_count()
    return {"arch": platform.machine(), "model": model or "unknown", "cores": cores,
            "vector": vector.replace("avx512f", "avx512"), "xla_max_isa": isa}


def versions() -> dict[str, str]:
    """{package: version} of `PACKAGES` that are installed, and "python"."""
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            pass
    return out


@functools.lru_cache(maxsize=1)
def _static() -> tuple[tuple[str, Any], ...]:
    return (("cpu", cpu()), ("versions", versions()))


def record() -> dict[str, Any]:
    """{"cpu": cpu(), "versions": versions(), "accelerator": jax's first device kind} for
    summary.json (the CPU and versions read once per process)."""
    d = jax.devices()[0]
    return {**{k: dict(v) for k, v in _static()},
            "accelerator": "cpu" if d.platform == "cpu" else str(getattr(d, "device_kind", d))}


def describe(rec: dict[str, Any] | None) -> str:
    """One line naming the hardware and versions of a recorded `record()`, e.g. 'AMD EPYC (2
    cores, avx512, XLA ISA AVX2), jax 0.10.2, mujoco 4.0.1' ('not recorded' for None)."""
    if not rec:
        return "not recorded"
    c, v = rec.get("cpu", {}), rec.get("versions", {})
    acc = rec.get("accelerator", "cpu")
    where = (f"{c.get('model', '?')} ({c.get('cores', '?')} cores, {c.get('vector') or 'no SIMD'}, "
             f"XLA ISA {c.get('xla_max_isa', '?')})")
    if acc != "cpu":
        where = f"{acc}, host {where}"
    libs = ", ".join(f"{k} {v[k]}" for k in ("jax", "mujoco") if k in v)
    return f"{where}, {libs}" if libs else where
