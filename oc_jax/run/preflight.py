"""Pre-flight checks: everything a command can reject is rejected here, before any file is written.

`oc-jax train` and `sweep` call `preflight` (config, env, output folder, checkpoint) before the run
loop creates its folder and compiles; `plot` and the commands that read a run (`eval`,
`plot-options`, `render`) call the path and size checks (`check_new_dir`, `check_new_file`,
`check_count`, `check_run_dir`), the checkpoint's (`check_identity`) and the engine's
(`check_engine`) -- the rules of evaluating and drawing are checked by the report modules that own
them, which call these (oc_jax/commands.py `check_analysis` puts them together; run/ never imports
report/). Each failed check raises `InputError` (or the error class it is given, or the
`ConfigError` / `HostEnvError` / `CheckpointError` of the layer that knows the rule) with one line
naming the argument or field and what is allowed; the command line turns any of them into exit
status 2. No check creates, changes or deletes a file; the env check
builds one host env and closes it, and the checkpoint check reads the latest checkpoint without
compiling anything.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import jax

from oc_jax.core.config import INT32_MAX, Config, ConfigError
from oc_jax.core.config import load as load_config
from oc_jax.envs.mjx_engine import EngineUnsupported, put_model
from oc_jax.envs.native import ThreadSettingError, thread_settings
from oc_jax.envs.registry import (
    UnknownEnvError,
    check_config,
    check_physics,
    is_host_env,
    resolve_physics,
)
from oc_jax.envs.tasks import TASKS, ModelError, load_model
from oc_jax.quiet import IsaSettingError, cpu_isa_setting
from oc_jax.run import checkpoint
from oc_jax.run.folders import (
    CONFIG_FILE,
    check_not_locked,
    check_output_file,
    check_replaceable,
    check_resumable,
)


class InputError(ValueError):
    """A command-line argument is invalid (path, format, size); the message is one line."""


def _nearest_existing(p: Path) -> Path:
    p = Path(os.path.abspath(p))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def is_utf8(text: str) -> bool:
    """`text` encodes as UTF-8 (not: bytes of another encoding, decoded as surrogates)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _check_creatable(p: Path, flag: str, error: type[Exception] = InputError) -> None:
    """`p` (absent) can be created: its names are printable (no control character, which would
    split every line that names it) and fit the filesystem, and its nearest existing ancestor is a
    writable folder."""
    if any(ord(c) < 32 or ord(c) == 127 for c in str(p)):
        raise error(f"{flag} {str(p)!r}: cannot be created: the name holds a control character "
                    "(a newline, a tab, ...); choose a printable name")
    if not str(p).isprintable() and not is_utf8(str(p)):
        raise error(f"{flag} {str(p)!r}: cannot be created: the name is not valid UTF-8 (it could "
                    "not be printed or recorded); choose a UTF-8 name")
    a = _nearest_existing(p)
    try:
        name_max = os.pathconf(a if a.is_dir() else a.parent, "PC_NAME_MAX")
        path_max = os.pathconf(a if a.is_dir() else a.parent, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    long = next((n for n in Path(os.path.abspath(p)).parts if len(os.fsencode(n)) > name_max), None)
    if long is not None or len(os.fsencode(os.path.abspath(p))) >= path_max:
        raise error(f"{flag} '{p}': cannot be created: "
                    + (f"a name is longer than {name_max} bytes" if long else
                       f"the path is longer than {path_max} bytes"))
    if not a.is_dir():
        raise error(f"{flag} '{p}': cannot be created: '{a}' is a file, not a folder")
    if not os.access(a, os.W_OK | os.X_OK):
        raise error(f"{flag} '{p}': cannot be created: folder '{a}' is not writable")


def check_new_dir(out: str | Path, overwrite: bool = False, what: str = "run folder",
                  flag: str = "--out", hint: str = "choose another --out or pass --overwrite",
                  kinds: tuple[str, ...] = ("run", "sweep"), error: type[Exception] = InputError) -> None:
    """`out` can become a new output folder: absent (and creatable), or an empty writable folder, or
    (with `overwrite`) a marked oc-jax folder of one of `kinds` that no process is writing
    (`folders.check_replaceable`); a file is never one. Else `error` (one line)."""
    p = Path(out)
    if not p.exists() and not p.is_symlink():
        _check_creatable(p, flag, error)
        return
    if not p.is_dir() or p.is_symlink():
        raise error(f"{flag} '{p}': is a file, not a folder: choose another {flag}")
    if any(p.iterdir()):
        check_not_locked(p, what, error)
        if not overwrite:
            raise error(f"{what} '{p}' already exists and is not empty: {hint}")
        check_replaceable(p, kinds, what, flag, error=error)
    if not os.access(p, os.W_OK | os.X_OK) or not os.access(_nearest_existing(p.parent), os.W_OK):
        raise error(f"{flag} '{p}': folder is not writable")


def check_new_file(path: str | Path, suffixes: Iterable[str], flag: str = "--out",
                   overwrite: bool = False, error: type[Exception] = InputError) -> None:
    """`path` can be written as an output file with one of `suffixes` (e.g. ('.png', '.pdf')):
    absent and creatable, or (with `overwrite`) a file oc-jax wrote (`folders.check_output_file`).
    Else `error` (one line)."""
    p, suffixes = Path(path), tuple(suffixes)
    if p.suffix.lower() not in suffixes:
        raise error(f"{flag} '{p}': must end in {' or '.join(suffixes)}")
    if p.exists() or p.is_symlink():
        check_output_file(p, overwrite, flag, error=error)
        if not os.access(p.parent, os.W_OK | os.X_OK):
            raise error(f"{flag} '{p}': its folder is not writable")
        return
    _check_creatable(p, flag, error)


def check_count(value: Any, flag: str, low: int = 1, high: int = INT32_MAX,
                error: type[Exception] = InputError) -> None:
    """An integer argument in [low, high]; else `error` (one line)."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise error(f"{flag}: must be an integer in [{low}, {high}] (got {value!r})")


def check_positive(value: Any, flag: str) -> None:
    """A finite number > 0 (None: not given, fine)."""
    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)
                                  and value > 0):
        raise InputError(f"{flag}: must be a finite number > 0 (got {value!r})")


def check_run_dir(run_dir: str | Path, flag: str = "RUN_DIR",
                  error: type[Exception] = InputError) -> Config:
    """A run folder: its config.yaml loads, naming an env the registry has -> the Config; else
    `error` (one line)."""
    p = Path(run_dir)
    if not (p / CONFIG_FILE).is_file():
        raise error(f"{flag} '{p}': is not a run folder (no {CONFIG_FILE})")
    try:
        return check_config(load_config(p / CONFIG_FILE))
    except ConfigError as e:
        raise error(f"{flag} '{p}': its config.yaml is not valid ({e})") from None


def check_env(config: Config) -> None:
    """The env of `config` can be built: its env and physics are ones the registry has
    (`registry.check_config`); a device env's physics engine runs on this device
    (`registry.resolve_physics`: native only on a CPU, not an engine the task lacks), its model file
    loads (`tasks.load_model`), on MJX the engine takes its model (`mjx_engine.put_model`) and, on
    the C engine, the thread settings parse (`native.thread_settings`); a host env is built once,
    its spaces checked, and closed (`oc_jax.envs.host_pool.check_env`). Any env: `OC_JAX_CPU_ISA`
    names an XLA instruction-set cap (`quiet.cpu_isa_setting`)."""
    check_config(config)
    try:
        cpu_isa_setting()
    except IsaSettingError as e:
        raise ConfigError(str(e)) from None
    if not is_host_env(config.env):
        try:
            engine = resolve_physics(config.env, config.physics)
            if config.env in TASKS:
                load_model(TASKS[config.env])
            if engine == "native":
                thread_settings()
        except (UnknownEnvError, ModelError, ThreadSettingError) as e:
            raise ConfigError(str(e)) from None
        if engine == "mjx" and config.env in TASKS:
            try:
                put_model(TASKS[config.env])
            except EngineUnsupported as e:
                raise ConfigError(str(e)) from None
        return
    # start-up: gymnasium and the host trainer load only for host envs
    from oc_jax.envs.host_pool import check_env as check_host_env  # start-up: gymnasium, host envs only
    from oc_jax.run.host_train import check_host_config  # start-up: gymnasium, host envs only

    check_host_config(config)
    check_host_env(config.env, config.episode_length)


def check_devices(config: Config) -> None:
    """Device runs: the seeds and envs can be laid out on `config.devices` (ShardingError if not)."""
    if is_host_env(config.env):
        return
    from oc_jax.run import sharding  # start-up: the sharded trainer (brax's normaliser), device runs only

    sharding.make_mesh(config.num_seeds, config.num_envs, config.devices)


def check_resume(run_dir: str | Path, config: Config) -> dict[str, Any]:
    """`run_dir` holds a readable checkpoint written with `config` -> its meta (CheckpointError)."""
    check_resumable(run_dir, InputError)
    meta = checkpoint.verify(Path(run_dir))
    checkpoint.check_config(meta, config, Path(run_dir))
    checkpoint.check_metrics(Path(run_dir), meta, list(range(config.seed, config.seed + config.num_seeds)))
    checkpoint.check_driver(meta, "host" if is_host_env(config.env) else "device", Path(run_dir))
    return meta


def preflight(config: Config, out: str | Path | None, resume: bool = False,
              overwrite: bool = False) -> None:
    """Every check `oc-jax train` makes before the run loop creates `out` and compiles: the env
    builds, the devices fit, `out` is a folder that can be written (None: under ./runs), and on
    `resume` the run folder's latest checkpoint is readable and belongs to `config`."""
    check_env(config)
    check_devices(config)
    if jax.process_index() != 0:  # multi-process: process 0 owns the folder (and may have made it)
        return
    if resume:
        check_resume(out, config)
        if not os.access(out, os.W_OK | os.X_OK):
            raise InputError(f"--resume '{out}': folder is not writable")
    else:
        check_new_dir(out if out is not None else Path("runs") / "new", overwrite)


def check_identity(run_dir: Path, config: Config) -> dict[str, Any]:
    """The latest checkpoint of `run_dir` reads whole and was written by the folder's own config
    (seed included), as a resume proves: a checkpoint copied in from another run is refused
    naming the first differing field -> its meta."""
    meta = checkpoint.verify(run_dir)
    checkpoint.check_config(meta, config, Path(run_dir))
    return meta


def check_engine(config: Config, env: str | None, physics: str | None) -> None:
    """`--physics` of an evaluation: the engine that `env` (None: the run's own) is evaluated on is
    one it has and runs on this device, and its env builds there (`check_env`)."""
    if physics is None:
        return
    try:
        check_physics(env or config.env, physics)
        check_env(config.replace(env=env or config.env, physics=physics))
    except (UnknownEnvError, ConfigError) as e:
        raise InputError(f"--physics {physics}: {e}") from None
