"""Pre-flight checks: everything a command can reject is rejected here, before any file is written.

`oc-jax train` and `sweep` call `preflight` (config, env, output folder, checkpoint) before the run
loop creates its folder and compiles; `eval`, `plot`, `plot-options` and `render` call the path and
size checks (`check_new_dir`, `check_new_file`, `check_count`, `check_run_dir`). Each failed check
raises `InputError` (or the `ConfigError` / `HostEnvError` / `CheckpointError` of the layer that
knows the rule) with one line naming the argument or field and what is allowed; the command line
turns any of them into exit status 2. No check creates, changes or deletes a file; the env check
builds one host env and closes it, and the checkpoint check reads the latest checkpoint without
compiling anything.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from oc_jax.core.config import INT32_MAX, Config, ConfigError
from oc_jax.envs.registry import is_host_env


class InputError(ValueError):
    """A command-line argument is invalid (path, format, size); the message is one line."""


def _nearest_existing(p: Path) -> Path:
    p = Path(os.path.abspath(p))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_creatable(p: Path, flag: str) -> None:
    """`p` (absent) can be created: its nearest existing ancestor is a writable folder."""
    a = _nearest_existing(p)
    if not a.is_dir():
        raise InputError(f"{flag} '{p}': cannot be created: '{a}' is a file, not a folder")
    if not os.access(a, os.W_OK | os.X_OK):
        raise InputError(f"{flag} '{p}': cannot be created: folder '{a}' is not writable")


def check_new_dir(out: str | Path, overwrite: bool = False, what: str = "run folder",
                  flag: str = "--out", hint: str = "choose another --out or pass --overwrite") -> None:
    """`out` can become a new output folder: absent (and creatable), or an empty writable folder, or
    (with `overwrite`) an existing writable one; a file is never one."""
    p = Path(out)
    if not p.exists():
        _check_creatable(p, flag)
        return
    if not p.is_dir():
        raise InputError(f"{flag} '{p}': is a file, not a folder: choose another {flag}")
    if any(p.iterdir()) and not overwrite:
        raise InputError(f"{what} '{p}' already exists and is not empty: {hint}")
    if not os.access(p, os.W_OK | os.X_OK) or not os.access(_nearest_existing(p.parent), os.W_OK):
        raise InputError(f"{flag} '{p}': folder is not writable")


def check_new_file(path: str | Path, suffixes: Iterable[str], flag: str = "--out",
                   exist_ok: bool = True) -> None:
    """`path` can be written as a new output file with one of `suffixes` (e.g. ('.png', '.pdf'))."""
    p, suffixes = Path(path), tuple(suffixes)
    if p.suffix.lower() not in suffixes:
        raise InputError(f"{flag} '{p}': must end in {' or '.join(suffixes)}")
    if p.exists():
        if p.is_dir():
            raise InputError(f"{flag} '{p}': is a folder, not a file")
        if not exist_ok:
            raise InputError(f"{flag} '{p}': already exists: pass another {flag}")
        if not os.access(p, os.W_OK):
            raise InputError(f"{flag} '{p}': file is not writable")
        return
    _check_creatable(p, flag)


def check_count(value: Any, flag: str, low: int = 1, high: int = INT32_MAX) -> None:
    """An integer argument in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise InputError(f"{flag}: must be an integer in [{low}, {high}] (got {value!r})")


def check_positive(value: Any, flag: str) -> None:
    """A finite number > 0 (None: not given, fine)."""
    import math

    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)
                                  and value > 0):
        raise InputError(f"{flag}: must be a finite number > 0 (got {value!r})")


def check_run_dir(run_dir: str | Path, flag: str = "RUN_DIR") -> Config:
    """A run folder: its config.yaml loads -> the Config."""
    from oc_jax.core import config as cfg

    p = Path(run_dir)
    if not (p / "config.yaml").is_file():
        raise InputError(f"{flag} '{p}': is not a run folder (no config.yaml)")
    try:
        return cfg.load(p / "config.yaml")
    except ConfigError as e:
        raise InputError(f"{flag} '{p}': its config.yaml is not valid ({e})") from None


def check_env(config: Config) -> None:
    """The env of `config` can be built: device envs are known names (config validation) whose
    physics engine runs on this device (`registry.resolve_physics`: native only on a CPU, not an
    engine the task lacks) and whose model file loads (`tasks.check_model`); a host env is built
    once, its spaces checked, and closed (`oc_jax.envs.host.check_env`)."""
    if not is_host_env(config.env):
        from oc_jax.envs.registry import UnknownEnvError, resolve_physics
        from oc_jax.envs.tasks import TASKS, ModelError, load_model

        try:
            engine = resolve_physics(config.env, config.physics)
            if config.env in TASKS:
                load_model(TASKS[config.env])
        except (UnknownEnvError, ModelError) as e:
            raise ConfigError(str(e)) from None
        if engine == "mjx" and config.env in TASKS:
            from oc_jax.envs.mjx_task import EngineUnsupported, put_model

            try:
                put_model(TASKS[config.env])
            except EngineUnsupported as e:
                raise ConfigError(str(e)) from None
        return
    from oc_jax.envs.host import check_env as check_host_env
    from oc_jax.run.host_train import check_host_config

    check_host_config(config)
    check_host_env(config.env, config.episode_length)


def check_devices(config: Config) -> None:
    """Device runs: the seeds and envs can be laid out on `config.devices` (ShardingError if not)."""
    if is_host_env(config.env):
        return
    from oc_jax.run import sharding

    sharding.make_mesh(config.num_seeds, config.num_envs, config.devices)


def check_resume(run_dir: str | Path, config: Config) -> dict[str, Any]:
    """`run_dir` holds a readable checkpoint written with `config` -> its meta (CheckpointError)."""
    from oc_jax.run import checkpoint

    meta = checkpoint.verify(Path(run_dir))
    checkpoint.check_config(meta, config, Path(run_dir))
    if is_host_env(config.env) and ("env" not in meta or "iteration" not in meta):
        raise checkpoint.CheckpointError(f"checkpoint in '{run_dir}' is not a host-env checkpoint")
    return meta


def preflight(config: Config, out: str | Path | None, resume: bool = False,
              overwrite: bool = False) -> None:
    """Every check `oc-jax train` makes before the run loop creates `out` and compiles: the env
    builds, the devices fit, `out` is a folder that can be written (None: under ./runs), and on
    `resume` the run folder's latest checkpoint is readable and belongs to `config`."""
    check_env(config)
    check_devices(config)
    import jax

    if jax.process_index() != 0:  # multi-process: process 0 owns the folder (and may have made it)
        return
    if resume:
        check_resume(out, config)
        if not os.access(out, os.W_OK | os.X_OK):
            raise InputError(f"--resume '{out}': folder is not writable")
    else:
        check_new_dir(out if out is not None else Path("runs") / "new", overwrite)
