"""oc-jax: Option-Critic with intra-option PPO, end-to-end in JAX (MJX envs on device).

Importing the package sets one XLA:CPU flag (unless the user set it):
`--xla_cpu_enable_concurrency_optimized_scheduler=false`. With jax 0.10's CPU
"concurrency-optimized" scheduler, init programs intermittently never finished their first
execution on 2-core machines (all XLA threads parked). The cause found later: batched LAPACK QRs
(the orthogonal init of vmapped seeds and stacked options) waiting on XLA:CPU's intra-op pool from
inside it; `networks.orthogonal` now runs those QRs one matrix at a time. The flag touches only the
CPU backend and changes no number.
It also installs `oc_jax.quiet.install_import_filter`, which drops the "Failed to import warp" lines
mujoco's MJX prints on import when NVIDIA warp is absent (the other lines such imports print pass).
"""

import os

_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_FLAG}=false").strip()

from oc_jax.quiet import install_import_filter  # noqa: E402

install_import_filter()

__version__ = "0.1.0"
