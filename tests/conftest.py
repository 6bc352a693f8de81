"""Test-wide settings: the CLI's XLA:CPU flag, full matmul precision, and a compilation cache.

The cache: each test process (each xdist worker) gets its own JAX persistent compilation cache in a
fresh temporary folder that it removes at exit. The suite compiles many identical programs (a
trainer rebuilt for the same config, a run and its resume, the same tiny config in several docs
commands); with the cache, each is compiled once per process. The cached executable is the compiled
one, so results are unchanged. JAX does not cache programs with host callbacks (the C engine's and
the host envs' callbacks), so those still compile each time. Per process (each xdist worker),
not shared between workers, so no two processes write one entry at once (jax's cache takes no lock
without the optional `filelock`); the `oc-jax` subprocesses a test starts while it waits inherit
its cache through the environment.
"""

import atexit
import os
import shutil
import tempfile

import jax

from oc_jax.quiet import configure_runtime

configure_runtime()  # the CLI's XLA:CPU flag, before jax initialises its backend

# Equivalence tests compare programs whose matmuls differ in shape; on GPUs the default float32
# matmul precision (TF32) alone differs by ~1e-3, so tests run at full precision everywhere.
jax.config.update("jax_default_matmul_precision", "highest")

if os.environ.get("OC_JAX_TEST_CACHE", "1") != "0":  # OC_JAX_TEST_CACHE=0: every program compiles
    _CACHE = tempfile.mkdtemp(prefix="oc-jax-test-xla-cache-")
    atexit.register(shutil.rmtree, _CACHE, True)
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)  # not the eager ops' tiny programs
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # the `oc-jax` subprocesses a test starts (and waits for) share its process's cache
    os.environ.update(JAX_COMPILATION_CACHE_DIR=_CACHE, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5",
                      JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
