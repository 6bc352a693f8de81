"""Sweep specs: the grid of cells a sweep is made of, and which cells share one compiled program.

A sweep is a base config, a grid of values (`num_options`, traced `HParams` keys such as lr /
epsilon / eta, or other static keys) and a list of seeds. A *cell* is one grid point x one seed,
i.e. one training run (`cells`). Cells whose static fields agree form a *group* that runs as ONE
compiled program (`groups`, `static_key`); with `pack` cells that differ only in `num_options` share
one `max_options`-wide program (`program_config`). `make_spec` reads a spec file and/or arguments
and checks every field's type and every cell's config; `parse_grid` / `parse_only` / `select` read
the command line's `--grid` and `--only`. No file is written here (oc_jax/run/sweep_folder.py).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from oc_jax.core.config import (
    FIELD_KINDS,
    HOST_FIELDS,
    INT32_MAX,
    Config,
    ConfigError,
    from_dict,
    load_dict,
    parse_overrides,
    read_yaml,
    resolve_config,
    to_dict,
    total_steps_note,
)
from oc_jax.envs.registry import check_config

SPEC_KEYS = ("config", "set", "options", "seeds", "grid")


class SweepError(ValueError):
    """Bad sweep spec or sweep folder (one line)."""


@dataclass(frozen=True)
class SweepSpec:
    base: dict[str, Any]  # resolved base config (to_dict)
    grid: dict[str, list[Any]]  # key -> values, in order (num_options first when given)
    seeds: list[int]
    note: str | None = field(default=None, compare=False)  # total_steps rounded (one line), if it was


@dataclass(frozen=True)
class Cell:
    name: str
    setting: dict[str, Any]  # grid key -> value
    seed: int
    config: Config  # resolved: base + setting, seed=s, num_seeds=1


def fmt_value(v: Any) -> str:
    """A grid value as cell names and `--only` spell it."""
    s = repr(v) if isinstance(v, float) else str(v)
    return s.replace("/", "_").replace(" ", "")


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def setting_label(setting: dict[str, Any]) -> str:
    return ", ".join(f"{k}={fmt_value(v)}" for k, v in setting.items()) or "base"


def _check_type(ok: bool, field: str, allowed: str, value: Any) -> None:
    if not ok:
        raise SweepError(f"sweep field '{field}': must be {allowed} (got {value!r})")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def make_spec(spec_path: str | Path | None = None, config: str | None = None,
              overrides: dict[str, Any] | None = None, options: list[int] | None = None,
              seeds: int | list[int] | None = None,
              grid: dict[str, list[Any]] | None = None) -> SweepSpec:
    """Sweep spec from a YAML file and/or arguments (arguments win). Every spec field is checked for
    type (one line naming it); a relative `config:` path is relative to the spec file."""
    d: dict[str, Any] = {}
    p = None
    if spec_path is not None:
        p = resolve_config(spec_path, "sweeps", "sweep spec")  # a file, or a built-in spec's name
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise SweepError(f"sweep spec '{spec_path}': cannot be read ({type(e).__name__})") from None
        d = read_yaml(text, f"sweep spec '{spec_path}'", SweepError) or {}
        if not isinstance(d, dict):
            raise SweepError(f"sweep spec '{spec_path}': must be a mapping with keys {', '.join(SPEC_KEYS)}")
        unknown = sorted(set(map(str, d)) - set(SPEC_KEYS))
        if unknown:
            raise SweepError(f"sweep spec key '{unknown[0]}': known keys are {', '.join(SPEC_KEYS)}")
        _check_type(d.get("config") is None or isinstance(d["config"], str), "config",
                    "a config file (relative to the spec) or a built-in config's name", d.get("config"))
        for k in ("set", "grid"):
            ok = d.get(k) is None or (isinstance(d[k], dict) and all(isinstance(x, str) for x in d[k]))
            _check_type(ok, k, "a mapping of config key: value" + ("s" if k == "grid" else ""), d.get(k))
        o = d.get("options")
        _check_type(o is None or _is_int(o) or (isinstance(o, list) and o and all(_is_int(x) for x in o)),
                    "options", "an option count or a list of option counts", o)
    base_path = config if config is not None else d.get("config")
    if config is None and base_path is not None and p is not None and not Path(base_path).is_absolute() \
            and (p.parent / base_path).is_file():
        base_path = p.parent / base_path  # a spec's `config:` is relative to the spec file
    sets = {**(d.get("set") or {}), **(overrides or {})}
    requested = load_dict(base_path, sets)
    base = _config(requested)
    note = total_steps_note(requested.get("total_steps", Config.total_steps), base)
    g: dict[str, list[Any]] = {}
    opts = options if options is not None else d.get("options")
    if opts is not None:
        g["num_options"] = list(opts) if isinstance(opts, (list, tuple)) else [opts]
    for k, v in (d.get("grid") or {}).items():  # each axis a list of values, as the CLI's KEY=V1,V2
        if not isinstance(v, (list, tuple)):
            raise SweepError(f"grid key '{k}': must be a list of values, e.g. {k}: [{v!r}] (got the "
                             f"single value {v!r}; a fixed value goes under 'set:')")
        g[k] = list(v)
    for k, v in (grid or {}).items():
        g[k] = list(v) if isinstance(v, (list, tuple)) else [v]
    for k, vals in g.items():
        if k not in FIELD_KINDS:
            raise SweepError(f"grid key '{k}': not a config key (known: {', '.join(FIELD_KINDS)})")
        if k in HOST_FIELDS:
            raise SweepError(f"grid key '{k}': host keys cannot be swept (use 'seeds' for seeds)")
        if any(isinstance(v, (list, dict)) for v in vals) and not isinstance(getattr(base, k), tuple):
            raise SweepError(f"grid key '{k}': its values must be single values (got {vals!r})")
        try:  # coerce to the field's type as the config does (YAML reads 1e-4 as a string)
            vals = g[k] = [_plain(getattr(_config({**to_dict(base), k: v}), k)) for v in vals]
        except ConfigError as e:
            raise ConfigError(f"grid key '{k}': {e}") from None
        if not vals or len(set(map(repr, vals))) != len(vals):
            raise SweepError(f"grid key '{k}': needs a non-empty list of distinct values (got {vals})")
    s = seeds if seeds is not None else d.get("seeds", 1)
    _check_type(_is_int(s) and 1 <= s <= INT32_MAX or isinstance(s, list) and bool(s) and all(
        _is_int(x) and 0 <= x <= INT32_MAX for x in s), "seeds",
        f"a count in [1, {INT32_MAX}] or a non-empty list of seeds in [0, {INT32_MAX}]", s)
    seed_list = list(range(base.seed, base.seed + s)) if isinstance(s, int) else list(s)
    if len(set(seed_list)) != len(seed_list):
        raise SweepError(f"sweep field 'seeds': seeds must be distinct (got {seed_list})")
    spec = SweepSpec(to_dict(base), g, seed_list, note)
    cells(spec)  # validates every cell's config
    return spec


def _config(d: dict[str, Any]) -> Config:
    """A cell's (or the base's) config: validated, its env and physics ones the registry has."""
    return check_config(from_dict(d))


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    """CLI `KEY=V1,V2,...` -> {key: [values]} (values read as YAML scalars)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise SweepError(f"grid '{item}': must be KEY=V1,V2,..., e.g. lr=1e-4,3e-4")
        k, v = item.split("=", 1)
        if not k.strip() or any(not x.strip() for x in v.split(",")):
            raise SweepError(f"grid '{item}': must be KEY=V1,V2,... with no empty value, e.g. "
                             "lr=1e-4,3e-4")
        out[k.strip()] = [parse_overrides([f"x={x}"])["x"] for x in v.split(",")]
    return out


def cells(spec: SweepSpec) -> list[Cell]:
    """Every grid point x seed, in grid order, seeds innermost."""
    keys = list(spec.grid)
    out = []
    for values in itertools.product(*(spec.grid[k] for k in keys)):
        setting = dict(zip(keys, values))
        for seed in spec.seeds:
            try:
                cfg = _config({**spec.base, **setting, "seed": seed, "num_seeds": 1})
            except ConfigError as e:
                raise ConfigError(f"sweep cell {setting_label(setting)}: {e}") from None
            name = ",".join([f"{k}={fmt_value(v)}" for k, v in setting.items()] + [f"seed={seed}"])
            out.append(Cell(name, setting, seed, cfg))
    return out


PACKED_KEYS = ("num_options", "max_options")  # static keys that may differ inside a packed program


def static_key(config: Config, pack: bool = True) -> str:
    """What must agree for cells to share one compiled program (everything but traced/host keys,
    and with `pack` the option count, which a padded program traces)."""
    d = {k: v for k, v in to_dict(config).items()
         if FIELD_KINDS[k] == "static" and not (pack and k in PACKED_KEYS)}
    return json.dumps(d, sort_keys=True)


def groups(cs: list[Cell], pack: bool = True) -> list[list[Cell]]:
    by: dict[str, list[Cell]] = {}
    for c in cs:
        by.setdefault(static_key(c.config, pack), []).append(c)
    return list(by.values())


def split_keys(spec: SweepSpec, pack: bool = True) -> list[str]:
    """The grid keys whose values need programs of their own (static keys, less the packed ones)."""
    return [k for k in spec.grid if FIELD_KINDS[k] == "static" and not (pack and k in PACKED_KEYS)]


def program_config(cs: list[Cell]) -> Config:
    """The config a group's program is built from: the first cell's, or, when the cells' option
    counts differ, one `max_options` wide (the largest count), each cell's count traced."""
    cfg = cs[0].config
    if all(c.config.num_options == cfg.num_options and c.config.max_options == cfg.max_options
           for c in cs):
        return cfg
    width = max(c.config.option_width for c in cs)
    return cfg.replace(num_options=width, max_options=width)


def parse_only(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise SweepError(f"--only '{item}': must be KEY=VALUE, e.g. num_options=2")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def select(cs: list[Cell], only: dict[str, str] | None) -> list[Cell]:
    """The cells matching every KEY=VALUE of `only` (all if empty); SweepError if none does."""
    chosen = [c for c in cs if _matches(c, only or {})]
    if not chosen:
        raise SweepError(f"--only {' '.join(f'{k}={v}' for k, v in (only or {}).items())}: matches no cell")
    return chosen


def _matches(cell: Cell, only: dict[str, str]) -> bool:
    vals = {**{k: fmt_value(v) for k, v in cell.setting.items()}, "seed": str(cell.seed)}
    for k, v in only.items():
        if k not in vals:
            raise SweepError(f"--only key '{k}': not a grid key of this sweep (grid: "
                             f"{', '.join(list(vals))})")
        raw = parse_overrides([f"x={v}"])["x"]
        try:  # read the value as the config reads it (1e-3 -> 0.001)
            want = fmt_value(_plain(getattr(cell.config.replace(**{k: raw}), k))) if k != "seed" else str(raw)
        except ConfigError:
            want = v
        if vals[k] != want:
            return False
    return True
