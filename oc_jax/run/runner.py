"""`oc-jax train`'s entry point: the config picks the driver, the host loop runs it.

`run(config, out_dir)` trains `config.num_seeds` seeds into a run folder: device envs through
`drivers.DeviceDriver` (seeds vmapped in one compiled program on the device mesh), host envs (gym:,
pyflyt:) through `drivers.HostDriver`; `loop.train` owns the folder, metrics, signals, checkpoints
and summary (see oc_jax/run/loop.py for the guarantees).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from oc_jax.core.config import Config
from oc_jax.quiet import configure_runtime
from oc_jax.run.drivers import make_driver
from oc_jax.run.loop import Curve, train


def run(config: Config, out_dir: str | Path | None = None, overwrite: bool = False,
        progress: bool = True, resume: bool = False, stop_after: int | None = None,
        curve: Curve | None = None) -> dict[str, Any]:
    """Train and write the run folder; returns the summary.

    With `resume=True`, `out_dir` must be a run folder with a checkpoint: training continues from it
    and the result is bit-identical to an uninterrupted run on the same device. `stop_after=k` runs
    at most k chunks in this call, then checkpoints and returns as if interrupted (time-sliced jobs).
    `curve(rows, path, title)` draws reward_curve.png at the end (`oc_jax.report.plots.plot_curve`,
    as `oc-jax train` passes; None: none).
    """
    configure_runtime()
    return train(make_driver(config), out_dir, overwrite=overwrite, progress=progress, resume=resume,
                 stop_after=stop_after, curve=curve)
