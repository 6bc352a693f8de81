"""Run configuration as data: one frozen, validated `Config`, split into two parts for JAX.

`Config` holds every setting a run reads, loaded from YAML and `--set KEY=VALUE` overrides. Each field
declares its kind once, next to it (`_static(default)`, `_traced(default)`, `_host(default)`), and
`FIELD_KINDS`, `TRACED_FIELDS`, `TRACED_SWITCHES`, `HOST_FIELDS`, `HParams` and the field tables
(`field_reference`, docs/config.md) are derived from those declarations:

* ``static``  -- sets array shapes or program structure (num_options, num_envs, horizon, network sizes,
  epochs, algo, option_policy, ...). Changing one recompiles. They are read from the hashable `Config`
  that `make_train` closes over.
* ``traced``  -- hyper-parameters that enter the compiled program as arrays (`HParams`: lr, epsilon, eta,
  clip, gamma, deliberation cost, GAE lambda, ...). One compiled program can `jax.vmap` over seeds *and*
  over these. The PPO techniques' on/off switches (`TRACED_SWITCHES`, the bool traced fields:
  observation / reward / advantage normalisation, value clipping, global gradient clipping, lr
  annealing) are bool arrays inside the program, so an ablation of them is one compiled program
  vmapped over the switch settings.
* ``host``    -- read only by the host shell (seed, number of seeds, logging).

Two names for the option axis, used the same way everywhere: ``option_width`` is its width (of the
networks and of the [O] metrics; `Config.option_width`, `OptionCriticNets.option_width`), and
``num_options`` the number of active options (`Config.num_options`, `HParams.num_options`). Unset
``max_options`` (static), the width is num_options and the program is the plain k-option one. Set
(>= num_options), the program is padded: the width is ``max_options`` and ``num_options`` enters it
as the traced int32 leaf ``HParams.num_options``; options >= num_options are inactive (never chosen,
no gradient, parameters and Adam states fixed), so cells with 1, 2 and 4 options vmap through one
program.

Every invalid value raises `ConfigError` with one line naming the field and the allowed values.
Sizes are bounded so that no on-device counter overflows: the step counters and seed indices are int32,
so `total_steps`, every other count, and `seed + num_seeds - 1` are at most 2**31 - 1 (`INT32_MAX`).

`total_steps` is a whole number of updates: a value that is not a multiple of `horizon` is rounded
down to one (`Config.total_steps` holds the rounded value, so config.yaml records the steps actually
run); `total_steps_note` gives the one-line notice the command line prints when that happens.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct

from oc_jax.envs import registry
from oc_jax.envs.registry import HOST_PREFIXES, is_host_env, known_envs

# a hung host step is told from a slow one after at least a second (below, every step of a busy
# machine "hangs" and the pool restarts forever), at most a day
MIN_STEP_TIMEOUT, MAX_STEP_TIMEOUT = 1.0, 86400.0


class ConfigError(ValueError):
    """A config value (or key) is invalid; the message is one line naming the field."""


STATIC, TRACED, HOST = "static", "traced", "host"  # the three kinds of a Config field


def _static(default: Any) -> Any:
    """A static field: shapes or program structure, read from the hashable Config (recompiles)."""
    return dataclasses.field(default=default, metadata={"kind": STATIC})


def _traced(default: Any) -> Any:
    """A traced field: a leaf of `HParams`, an array inside the program (float32; bool switches)."""
    return dataclasses.field(default=default, metadata={"kind": TRACED})


def _host(default: Any) -> Any:
    """A host field: read only by the host shell."""
    return dataclasses.field(default=default, metadata={"kind": HOST})


@dataclasses.dataclass(frozen=True)
class Config:
    # --- static: shapes and program structure -------------------------------------------------
    env: str = _static("InvertedPendulum-v5")
    num_options: int = _static(2)
    total_steps: int = _static(150_000)  # env steps per seed; rounded down to a multiple of horizon
    num_envs: int = _static(8)  # parallel envs per seed
    horizon: int = _static(2048)  # env steps per update per seed, across its envs (paper: T)
    update_epochs: int = _static(10)  # K
    num_minibatches: int = _static(32)  # M minibatches per epoch
    hidden_sizes: tuple[int, ...] = _static((64, 64))
    activation: str = _static("tanh")
    episode_length: int = _static(1000)
    init_log_std: float = _static(0.0)
    iters_per_chunk: int = _static(5)  # updates per compiled chunk (the largest divisor <= this)
    algo: str = _static("oc")  # oc: option-critic; ppo: PPO = one option that never terminates (no beta net)
    option_policy: str = _static("epsilon_greedy")  # over options: epsilon_greedy (paper) | softmax
    advantage: str = _static("one_step")  # one_step: Q_U - Q (paper) | gae: lambda-returns (PPOC / PPO)
    reset_pool: bool = _static(False)  # device envs: auto-reset states drawn once per rollout, not every step
    max_options: int | None = _static(None)  # network width; None: num_options (set: num_options is traced)
    physics: str = _static("auto")  # MuJoCo envs: auto | native (MuJoCo C, CPU) | mjx (envs/registry.py)
    interest: bool = _static(False)  # interest functions I_w(s) over the policy over options (Khetarpal 2020)
    diagnostics: bool = _static(False)  # log the collapse diagnostics (diag/* metrics) every update
    # --- traced: hyper-parameters (HParams) ---------------------------------------------------
    lr: float = _traced(3e-4)
    epsilon: float = _traced(0.15)  # epsilon-greedy policy over options
    eta: float = _traced(0.01)  # termination margin, eq. (2)
    deliberation_cost: float = _traced(0.0)  # c, charged on option termination (r_hat = r - c)
    clip_eps: float = _traced(0.2)  # PPO clip range, eq. (3)
    gamma: float = _traced(0.99)
    ent_coef: float = _traced(0.0)  # intra-option entropy bonus
    max_grad_norm: float = _traced(0.5)  # per network and option (or global_grad_clip); inf disables
    gae_lambda: float = _traced(0.95)  # lambda of the lambda-returns (advantage: gae); 0 gives one_step
    vf_coef: float = _traced(1.0)  # critic loss weight (matters with grad_clip: global; PPO uses 0.5)
    option_ent_coef: float = _traced(0.01)  # entropy bonus of the softmax policy over options
    option_ent_floor: float = _traced(0.0)  # h_min (nats): hinge penalty below it on H(pi_Omega) (0: off)
    option_ent_floor_coef: float = _traced(1.0)  # weight of the entropy-floor hinge
    diversity_coef: float = _traced(0.0)  # tau of DEOC's reward r~ = (1 - tau) r + tau D(s) (0: off)
    beta_floor: float = _traced(0.0)  # b: every termination is b + (1 - b) beta_w(s') (0: off)
    beta_target_duration: float = _traced(0.0)  # D: rate prior on beta toward 1 / D per option (0: off)
    beta_reg_coef: float = _traced(1.0)  # weight of the termination rate prior
    normalize_obs: bool = _traced(False)  # running mean/std observation normalisation (clipped to +-10)
    normalize_reward: bool = _traced(False)  # scale rewards by the running std of the discounted return
    normalize_advantage: bool = _traced(False)  # per-minibatch advantage standardisation
    clip_value_loss: bool = _traced(False)  # PPO's clipped value loss (clip range clip_eps)
    global_grad_clip: bool = _traced(False)  # one gradient norm over all networks and options (PPO)
    anneal_lr: bool = _traced(False)  # linear decay of lr to 0 over the run (CleanRL)
    anneal_eta: bool = _traced(False)  # linear decay of the termination margin eta to 0 over the run
    # --- host ------------------------------------------------------------------------------------
    seed: int = _host(0)
    num_seeds: int = _host(1)
    tensorboard: bool = _host(False)
    checkpoint_every: int = _host(10)  # chunks between checkpoints (0: only at the end)
    devices: int | str = _host("all")  # devices to shard seeds/envs over: "all" or a count
    host_vector: str = _host("sync")  # host envs (gym:/pyflyt:): gymnasium "sync" or "async"
    host_step_timeout: float = _host(60.0)  # host envs, async: seconds until a step is hung (0: never)

    # ----------------------------------------------------------------------------------------------
    def __post_init__(self) -> None:
        _validate(self)
        if self.total_steps % self.horizon:  # whole updates only: record the steps actually run
            object.__setattr__(self, "total_steps", self.total_steps // self.horizon * self.horizon)

    @property
    def rollout_length(self) -> int:
        """Sequential env steps per update (horizon / num_envs)."""
        return self.horizon // self.num_envs

    @property
    def num_iterations(self) -> int:
        """Number of updates per seed (total_steps // horizon)."""
        return self.total_steps // self.horizon

    @property
    def minibatch_size(self) -> int:
        return self.horizon // self.num_minibatches

    @property
    def chunk_iterations(self) -> int:
        """Updates per compiled chunk: the largest divisor of num_iterations <= iters_per_chunk,
        so every chunk has the same shape and the host loop never recompiles."""
        n = self.num_iterations
        return max(d for d in range(1, min(self.iters_per_chunk, n) + 1) if n % d == 0)

    @property
    def option_width(self) -> int:
        """Width of the option axis of the networks and of [O] metrics (max_options, else num_options)."""
        return self.num_options if self.max_options is None else self.max_options

    def hparams(self) -> HParams:
        """The traced fields as arrays: float32 numbers, bool switches, and the int32 active option
        count `num_options` (read only when the option axis is padded, `max_options` set)."""
        return HParams(**{k: (jnp.bool_ if k in TRACED_SWITCHES else jnp.float32)(getattr(self, k))
                          for k in TRACED_FIELDS}, num_options=jnp.int32(self.num_options))

    def replace(self, **kw: Any) -> Config:
        return from_dict({**to_dict(self), **kw})


_FIELD_TYPES = {f.name: f.type for f in dataclasses.fields(Config)}


def _kinds() -> dict[str, str]:
    kinds = {}
    for f in dataclasses.fields(Config):
        if f.metadata.get("kind") not in (STATIC, TRACED, HOST):
            raise TypeError(f"Config field '{f.name}' declares no kind: write "
                            f"`{f.name}: {f.type} = _static(...)`, `_traced(...)` or `_host(...)`")
        kinds[f.name] = f.metadata["kind"]
    return kinds


FIELD_KINDS = _kinds()  # key -> static / traced / host, as each field declares it
TRACED_FIELDS = tuple(k for k, kind in FIELD_KINDS.items() if kind == TRACED)
TRACED_SWITCHES = tuple(k for k in TRACED_FIELDS if _FIELD_TYPES[k] == "bool")  # bool leaves
HOST_FIELDS = tuple(k for k, kind in FIELD_KINDS.items() if kind == HOST)


def _hparams_class() -> type:
    fields = {k: "jax.Array" for k in (*TRACED_FIELDS, "num_options")}
    doc = ("Traced hyper-parameters, one leaf per traced Config field (in Config order: "
           f"{', '.join(TRACED_FIELDS)}), then `num_options`, the active option count (int32; read "
           "only when the option axis is padded). Numbers are float32, the switches "
           f"({', '.join(TRACED_SWITCHES)}) bool; each leaf is a scalar, or [n] when vmapped.")
    return struct.dataclass(type("HParams", (), {"__annotations__": fields, "__doc__": doc,
                                                 "__module__": __name__, "__qualname__": "HParams"}))


HParams = _hparams_class()  # derived from the field kinds, so a traced field is declared once
ACTIVATIONS = ("tanh", "relu", "elu", "gelu")
ALGOS = ("oc", "ppo")
OPTION_POLICIES = ("epsilon_greedy", "softmax")
ADVANTAGES = ("one_step", "gae")
HOST_VECTORS = ("sync", "async")
INT32_MAX = 2**31 - 1  # on-device step counters and seed indices are int32


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


def _check(ok: bool, field: str, allowed: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"config field '{field}': must be {allowed} (got {value!r})")


FLOAT32_MAX = float(np.finfo(np.float32).max)  # 3.4028235e38
FLOAT32_TINY = float(np.finfo(np.float32).tiny)  # 1.1754944e-38, the smallest normal float32
INT32_MIN = -(2**31)


def _type_range(name: str, v: Any) -> None:
    """Every number fits the type it becomes inside the program, whatever the field (derived from
    the value and the field's annotation, so every field gets it): floats are float32 there (a
    finite value must be 0 or a normal float32, |v| in [1.2e-38, 3.4e38]: lr=1e39 would overflow
    to inf and lr=1e-46 underflow to 0), integers int32. Lists (hidden_sizes) item by item."""
    if isinstance(v, (list, tuple)):
        for x in v:
            _type_range(name, x)
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return
    if isinstance(v, int) and "int" in str(_FIELD_TYPES.get(name, "")):
        _check(INT32_MIN <= v <= INT32_MAX, name, f"an integer int32 can hold, in [{INT32_MIN}, {INT32_MAX}]",
               v)
        return
    if math.isfinite(v) and v != 0:
        _check(FLOAT32_TINY <= abs(v) <= FLOAT32_MAX, name,
               f"0 or a number float32 can hold, {FLOAT32_TINY:.8g} <= |x| <= {FLOAT32_MAX:.8g}", v)


def _validate(c: Config) -> None:
    PHYSICS, UnknownEnvError, check_physics = (registry.PHYSICS, registry.UnknownEnvError,
                                               registry.check_physics)

    _check(c.env in known_envs() or is_host_env(c.env), "env",
           f"one of {', '.join(known_envs())}, or {' / '.join(p + '<id>' for p in HOST_PREFIXES)}",
           c.env)
    _check(c.physics in PHYSICS, "physics", f"one of {', '.join(PHYSICS)}", c.physics)
    if is_host_env(c.env):
        _check(c.physics == "auto", "physics",
               "auto with a host env (gymnasium / PyFlyt step their own physics)", c.physics)
    else:
        try:
            check_physics(c.env, c.physics)
        except UnknownEnvError as e:
            raise ConfigError(str(e)) from None
    for name in ("num_options", "total_steps", "num_envs", "horizon", "update_epochs",
                 "num_minibatches", "episode_length", "iters_per_chunk", "num_seeds"):
        v = getattr(c, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= INT32_MAX, name,
               f"an integer in [1, {INT32_MAX}]", v)
    _check(c.max_options is None or (isinstance(c.max_options, int) and not isinstance(c.max_options, bool)
                                     and c.max_options >= c.num_options), "max_options",
           f"unset (null) or an integer >= num_options={c.num_options}", c.max_options)
    for name in ("seed", "checkpoint_every"):
        v = getattr(c, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= INT32_MAX, name,
               f"an integer in [0, {INT32_MAX}]", v)
    _check(c.seed + c.num_seeds - 1 <= INT32_MAX, "seed",
           f"<= {INT32_MAX} - (num_seeds - 1) (seed indices are int32)", c.seed)
    _check(c.num_seeds * c.num_envs <= INT32_MAX, "num_envs",
           f"<= {INT32_MAX} // num_seeds={c.num_seeds} (env indices are int32)", c.num_envs)
    _check(c.horizon % c.num_envs == 0, "horizon",
           f"a multiple of num_envs={c.num_envs} (horizon = num_envs x rollout length)", c.horizon)
    _check(c.horizon % c.num_minibatches == 0, "num_minibatches",
           f"a divisor of horizon={c.horizon}", c.num_minibatches)
    _check(c.total_steps >= c.horizon, "total_steps", f">= horizon={c.horizon}", c.total_steps)
    _check(len(c.hidden_sizes) >= 1 and all(isinstance(h, int) and not isinstance(h, bool)
                                            and 1 <= h <= INT32_MAX for h in c.hidden_sizes),
           "hidden_sizes", f"a non-empty list of integers in [1, {INT32_MAX}]", list(c.hidden_sizes))
    _check(c.activation in ACTIVATIONS, "activation", f"one of {', '.join(ACTIVATIONS)}",
           c.activation)
    for name, allowed in (("algo", ALGOS), ("option_policy", OPTION_POLICIES),
                          ("advantage", ADVANTAGES)):
        v = getattr(c, name)
        _check(v in allowed, name, f"one of {', '.join(allowed)}", v)
    if c.algo == "ppo":
        _check(c.num_options == 1, "num_options", "1 with algo: ppo (PPO is the one-option agent)",
               c.num_options)
        _check(c.max_options in (None, 1), "max_options", "unset or 1 with algo: ppo", c.max_options)
        _check(c.option_policy == "epsilon_greedy", "option_policy",
               "epsilon_greedy with algo: ppo (one option: nothing to choose)", c.option_policy)
    for name in ("tensorboard", "reset_pool", "interest", "diagnostics") + TRACED_SWITCHES:
        _check(isinstance(getattr(c, name), bool), name, "true or false", getattr(c, name))
    for name in tuple(n for n in TRACED_FIELDS if n not in TRACED_SWITCHES) + ("init_log_std",):
        v = getattr(c, name)
        _check(isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v), name,
               "a number", v)
    _check(c.lr > 0 and math.isfinite(c.lr), "lr", "a finite number > 0", c.lr)
    _check(0.0 <= c.epsilon <= 1.0, "epsilon", "in [0, 1]", c.epsilon)
    _check(0.0 <= c.gamma <= 1.0, "gamma", "in [0, 1]", c.gamma)
    _check(0.0 < c.clip_eps < 1.0, "clip_eps", "in (0, 1)", c.clip_eps)
    _check(c.deliberation_cost >= 0 and math.isfinite(c.deliberation_cost), "deliberation_cost",
           "a finite number >= 0", c.deliberation_cost)
    _check(math.isfinite(c.eta), "eta", "a finite number", c.eta)
    _check(math.isfinite(c.init_log_std), "init_log_std", "a finite number", c.init_log_std)
    _check(c.ent_coef >= 0 and math.isfinite(c.ent_coef), "ent_coef", "a finite number >= 0",
           c.ent_coef)
    _check(c.max_grad_norm > 0, "max_grad_norm", "a number > 0 (inf disables clipping)",
           c.max_grad_norm)
    _check(0.0 <= c.gae_lambda <= 1.0, "gae_lambda", "in [0, 1]", c.gae_lambda)
    _check(c.vf_coef >= 0 and math.isfinite(c.vf_coef), "vf_coef", "a finite number >= 0", c.vf_coef)
    _check(c.option_ent_coef >= 0 and math.isfinite(c.option_ent_coef), "option_ent_coef",
           "a finite number >= 0", c.option_ent_coef)
    _check(c.option_ent_floor >= 0 and math.isfinite(c.option_ent_floor), "option_ent_floor",
           "a finite number >= 0 (nats; 0: off)", c.option_ent_floor)
    _check(c.option_ent_floor_coef >= 0 and math.isfinite(c.option_ent_floor_coef),
           "option_ent_floor_coef", "a finite number >= 0", c.option_ent_floor_coef)
    _check(0.0 <= c.diversity_coef <= 1.0, "diversity_coef", "in [0, 1]", c.diversity_coef)
    _check(0.0 <= c.beta_floor < 1.0, "beta_floor", "in [0, 1) (0: off)", c.beta_floor)
    _check(c.beta_target_duration == 0.0 or 1.0 <= c.beta_target_duration < math.inf,
           "beta_target_duration", "0 (off) or a finite number of steps >= 1", c.beta_target_duration)
    _check(c.beta_reg_coef >= 0 and math.isfinite(c.beta_reg_coef), "beta_reg_coef",
           "a finite number >= 0", c.beta_reg_coef)
    for name in ("beta_floor", "beta_target_duration"):
        _check(c.algo == "oc" or getattr(c, name) == 0.0, name,
               "0 with algo: ppo (no termination network)", getattr(c, name))
    _check(not c.interest or c.algo == "oc", "interest", "false with algo: ppo (one option: nothing "
           "to choose)", c.interest)
    _check(c.devices == "all" or (isinstance(c.devices, int) and not isinstance(c.devices, bool)
                                  and c.devices >= 1), "devices", "'all' or an integer >= 1", c.devices)
    _check(c.host_vector in HOST_VECTORS, "host_vector", f"one of {', '.join(HOST_VECTORS)}",
           c.host_vector)
    _check(_is_number(c.host_step_timeout) and (c.host_step_timeout == 0 or MIN_STEP_TIMEOUT
                                                 <= c.host_step_timeout <= MAX_STEP_TIMEOUT),
           "host_step_timeout", f"0 (no timeout) or seconds in [{MIN_STEP_TIMEOUT:g}, "
           f"{MAX_STEP_TIMEOUT:g}]", c.host_step_timeout)
    for f in dataclasses.fields(c):  # last: each field's own range (narrower) speaks first
        _type_range(f.name, getattr(c, f.name))


def _as_int(v: Any) -> int | None:
    """An integer from an int, an integer-valued float or a numeric string; None otherwise (bools
    and fractional values are not integers)."""
    if isinstance(v, str):
        try:
            v = float(v.strip())
        except ValueError:
            return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return int(v) if isinstance(v, int) or (math.isfinite(v) and v.is_integer()) else None


def _coerce(key: str, value: Any) -> Any:
    """Coerce YAML / CLI values to the field's type, with a one-line error on mismatch."""
    t = _FIELD_TYPES[key]
    default = getattr(Config, key, None) if key != "hidden_sizes" else (64, 64)
    if key == "hidden_sizes":
        if isinstance(value, str):  # "64,64" (a YAML string); brackets only as one matched pair
            raw, text = value, value.strip()
            if text.startswith("[") and text.endswith("]"):
                text = text[1:-1]
            value = text.split(",")
            if "[" in text or "]" in text or any(not v.strip() for v in value):
                raise ConfigError(f"config field 'hidden_sizes': must be a list of integers, e.g. "
                                  f"[64, 64] (got {raw!r})")
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config field 'hidden_sizes': must be a list of integers (got {value!r})")
        out = tuple(_as_int(v) for v in value)
        if any(v is None for v in out):
            raise ConfigError(f"config field 'hidden_sizes': must be a list of integers (got {value!r})")
        return out
    if key == "max_options":  # null / None: the plain program (width num_options)
        if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null", "")):
            return None
        i = _as_int(value)
        return value if i is None else i
    if key == "devices":  # "all" or a count; "4" from a quoted YAML value counts too
        return int(value) if isinstance(value, str) and value.strip().isdigit() else value
    if isinstance(default, bool) or t == "bool":
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        return value
    if isinstance(default, int) or t == "int":
        if isinstance(value, str):
            try:
                return int(float(value)) if float(value).is_integer() else value
            except ValueError:
                return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        return value
    if isinstance(default, float) or t == "float":
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                return value
        if isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        return value
    return value


def from_dict(d: dict[str, Any]) -> Config:
    """Build a validated Config; unknown keys are an error listing the known ones."""
    unknown = sorted(set(d) - set(_FIELD_TYPES))
    if unknown:
        raise ConfigError(
            f"unknown config key '{unknown[0]}': known keys are {', '.join(_FIELD_TYPES)}")
    return Config(**{k: _coerce(k, v) for k, v in d.items()})


def to_dict(c: Config) -> dict[str, Any]:
    d = dataclasses.asdict(c)
    d["hidden_sizes"] = list(c.hidden_sizes)
    return d


class _StrictLoader(yaml.SafeLoader):
    """YAML's safe loader that refuses a mapping with the same key twice (plain YAML keeps the
    last one silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
            except TypeError:  # an unhashable key: the constructor below says so
                break
            if dup:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (line {key_node.start_mark.line + 1})",
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                              _StrictLoader.construct_mapping)


def read_yaml(text: str, what: str, error: type[Exception] = None) -> Any:
    """`text` as YAML, strictly: a duplicate key, a document nested too deeply to read, or text
    that is not YAML raises `error` (default ConfigError) with one line naming `what` and why."""
    error = error or ConfigError
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as e:
        raise error(f"{what}: not valid YAML ({' '.join(str(e).split())[:200]})") from None
    except RecursionError:
        raise error(f"{what}: nested too deeply to read") from None


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings (values read as YAML scalars/lists; text that is not YAML stays
    a string, which the field's check then accepts or refuses). A key given twice is refused."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override '{item}': must be KEY=VALUE, e.g. num_options=4")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = read_yaml(v, f"override '{k.strip()}'")
        except ConfigError as e:
            if "nested too deeply" in str(e):
                raise
            out[k.strip()] = v
    return out


def builtin_config_dir() -> Path:
    """The shipped configs: `oc_jax/configs` in an installed wheel (pyproject maps the top-level
    configs/ folder there), the top-level configs/ folder in a source checkout or editable install."""
    pkg = Path(__file__).resolve().parents[1]
    return pkg / "configs" if (pkg / "configs").is_dir() else pkg.parent / "configs"


def builtin_configs(sub: str = "") -> tuple[str, ...]:
    """Names of the built-in configs (`sub="sweeps"`: of the built-in sweep specs), sorted."""
    d = builtin_config_dir() / sub
    return tuple(sorted(p.stem for p in d.glob("*.yaml"))) if d.is_dir() else ()


def resolve_config(path: str | Path, sub: str = "", what: str = "config file") -> Path:
    """A config argument as a file: an existing path as given, else a bare name (`hopper`,
    `hopper.yaml`) of a built-in config (`sub="sweeps"`: a built-in sweep spec). Raises ConfigError
    naming the built-in ones when it is neither."""
    p = Path(path)
    if p.is_file():
        return p
    name = str(path)
    if "/" not in name and "\\" not in name:
        q = builtin_config_dir() / sub / (name if name.endswith((".yaml", ".yml")) else name + ".yaml")
        if q.is_file():
            return q
        raise ConfigError(f"{what} '{path}': not found, and not a built-in name (built-in: "
                          f"{', '.join(builtin_configs(sub))})")
    raise ConfigError(f"{what} '{path}': not found")


def total_steps_note(requested: Any, config: Config) -> str | None:
    """The one-line notice for a `total_steps` that `Config` rounded down to whole updates (None if
    `requested` was already a multiple of horizon)."""
    req = _as_int(requested)
    if req is None or req == config.total_steps:
        return None
    return (f"total_steps={req} is not a multiple of horizon={config.horizon}: rounded down to "
            f"{config.total_steps} ({config.num_iterations} updates), the value written to config.yaml")


def load(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Load a YAML config (or the built-in defaults when `path` is None) and apply overrides. `path`
    is a file, or the bare name of a built-in config (`resolve_config`: `--config hopper`)."""
    return from_dict(load_dict(path, overrides))


def load_dict(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The requested settings, before validation: the YAML file's mapping updated by `overrides`."""
    d: dict[str, Any] = {}
    if path is not None:
        p = resolve_config(path)
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"config file '{path}': cannot be read ({type(e).__name__})") from None
        loaded = read_yaml(text, f"config file '{path}'") or {}
        if not isinstance(loaded, dict):
            raise ConfigError(f"config file '{path}': must be a mapping of key: value")
        d.update(loaded)
    d.update(overrides or {})
    return d


# --- reference: what each key means and which values it takes (data for `oc-jax config` and
# docs/config.md, generated from here; tests/test_config.py checks every field has an entry) -----
def _env_allowed() -> str:
    return f"one of {', '.join(known_envs())}, or {' / '.join(p + '<id>' for p in HOST_PREFIXES)}"


_POS, _NONNEG, _NUM, _BOOL = "integer >= 1", "integer >= 0", "number", "true / false"
FIELD_DOCS: dict[str, tuple[str, str]] = {  # key -> (meaning, allowed values)
    "env": ("environment: a device (MJX) env name, or a host env gym:<gymnasium id> / pyflyt:<PyFlyt id>",
            "{env}"),
    "num_options": ("number of active options (1 with algo: ppo)", _POS),
    "total_steps": ("env steps per seed", f"{_POS}, >= horizon"),
    "num_envs": ("parallel envs per seed", _POS),
    "horizon": ("env steps per update per seed, across its envs (the paper's T)",
                f"{_POS}, a multiple of num_envs"),
    "update_epochs": ("epochs over each rollout (K)", _POS),
    "num_minibatches": ("minibatches per epoch (M)", f"{_POS}, a divisor of horizon"),
    "hidden_sizes": ("hidden layer widths of every network", "list of integers >= 1, e.g. [64, 64]"),
    "activation": ("hidden-layer activation", " / ".join(ACTIVATIONS)),
    "episode_length": ("time limit: steps before an episode is truncated", _POS),
    "init_log_std": ("initial log standard deviation of the Gaussian intra-option policies", _NUM),
    "iters_per_chunk": ("updates per compiled host-loop chunk (the largest divisor of the update count "
                        "<= this is used)", _POS),
    "algo": ("oc: option-critic; ppo: PPO = one option that never terminates (no termination net)",
             " / ".join(ALGOS)),
    "option_policy": ("policy over options: epsilon_greedy (the paper) or softmax (PPOC)",
                      " / ".join(OPTION_POLICIES)),
    "advantage": ("one_step: Q_U - Q (the paper); gae: lambda-returns (PPOC / PPO)",
                  " / ".join(ADVANTAGES)),
    "reset_pool": ("device envs: auto-reset states drawn once per rollout, not every step", _BOOL),
    "max_options": ("pads the option axis: its width (option_width) when set (>= num_options), and "
                    "num_options is traced, so 1-, 2- and 4-option agents share one program "
                    "(docs/sweeps.md)",
                    "null (= num_options) or an integer >= num_options"),
    "physics": ("MuJoCo envs: the physics engine; auto: native on a CPU device, mjx elsewhere; native: "
                "MuJoCo's C engine through a callback (CPU only); mjx: MJX (brax ports: mjx only)",
                " / ".join(("auto", "native", "mjx"))),
    "interest": ("interest functions I_w(s) in (0, 1) that reweight the policy over options, "
                 "pi_I(w|s) ~ I_w(s) pi_Omega(w|s), learned by the interest gradient (Khetarpal et al. "
                 "2020; docs/options.md)", _BOOL),
    "diagnostics": ("log the collapse diagnostics every update: per-option advantage scale, "
                    "termination and usage by value region, non-greedy picks, Q_Omega gap "
                    "(diag/* metrics; docs/options.md)", _BOOL),
    "lr": ("Adam learning rate", "number > 0"),
    "epsilon": ("epsilon of the epsilon-greedy policy over options", "number in [0, 1]"),
    "eta": ("termination margin, eq. (2)", _NUM),
    "deliberation_cost": ("c, charged on option termination (r_hat = r - c)", "number >= 0"),
    "clip_eps": ("PPO clip range, eq. (3) (and of the clipped value loss)", "number in (0, 1)"),
    "gamma": ("discount", "number in [0, 1]"),
    "ent_coef": ("intra-option entropy bonus", "number >= 0"),
    "max_grad_norm": ("gradient-norm clip per network and option (or global, global_grad_clip)",
                      "number > 0 (inf disables)"),
    "gae_lambda": ("lambda of the lambda-returns (advantage: gae); 0 gives one_step", "number in [0, 1]"),
    "vf_coef": ("critic loss weight (matters with global_grad_clip; PPO uses 0.5)", "number >= 0"),
    "option_ent_coef": ("entropy bonus of the softmax policy over options", "number >= 0"),
    "option_ent_floor": ("h_min: hinge penalty coef * max(0, h_min - H(pi_Omega(.|s'))) on the policy "
                         "over options' entropy (softmax or interest; 0: off)", "number >= 0 (nats)"),
    "option_ent_floor_coef": ("weight of the option-entropy floor's hinge", "number >= 0"),
    "diversity_coef": ("tau of the Diversity-Enriched Option-Critic reward (1 - tau) r + tau D(s), "
                       "D = mean pairwise KL between the options' action distributions (0: off)",
                       "number in [0, 1]"),
    "beta_floor": ("b: minimum termination probability; every option terminates with probability "
                   "b + (1 - b) beta_w(s'), in acting, the targets and the termination loss (0: off)",
                   "number in [0, 1)"),
    "beta_target_duration": ("D: termination rate prior, beta_reg_coef * KL(Bernoulli(mean beta_w) || "
                             "Bernoulli(1/D)) per option over its live arrivals (a geometric duration "
                             "of mean D has beta = 1/D; 0: off)", "0, or a number >= 1 (steps)"),
    "beta_reg_coef": ("weight of the termination rate prior (beta_target_duration)", "number >= 0"),
    "normalize_obs": ("running mean/std observation normalisation (clipped to +-10)", _BOOL),
    "normalize_reward": ("scale rewards by the running std of the discounted return", _BOOL),
    "normalize_advantage": ("per-minibatch advantage standardisation", _BOOL),
    "clip_value_loss": ("PPO's clipped value loss (clip range clip_eps)", _BOOL),
    "global_grad_clip": ("one gradient norm over all networks and options (PPO)", _BOOL),
    "anneal_lr": ("linear decay of lr to 0 over the run (CleanRL)", _BOOL),
    "anneal_eta": ("linear decay of the termination margin eta to 0 over the run (eq. 2's margin "
                   "at update i is eta (1 - i / updates))", _BOOL),
    "seed": ("first seed (seeds are seed .. seed + num_seeds - 1)", _NONNEG),
    "num_seeds": ("seeds, vmapped in one compiled program", _POS),
    "tensorboard": ("also write TensorBoard event files", _BOOL),
    "checkpoint_every": ("chunks between checkpoints (0: only at the end)", _NONNEG),
    "devices": ("devices to shard seeds and envs over", "all, or an integer >= 1"),
    "host_vector": ("host envs: gymnasium vector env, sync or async (worker processes)",
                    " / ".join(HOST_VECTORS)),
    "host_step_timeout": ("host envs, async: seconds before a step counts as hung (0: never)",
                          "number >= 0"),
}


def field_reference(c: Config | None = None) -> list[dict[str, Any]]:
    """One row per config key, in `Config` order: key, value (of `c`, default `Config()`), default,
    kind (static / traced / host, `FIELD_KINDS`), allowed values and meaning (`FIELD_DOCS`)."""
    c = c if c is not None else Config()
    d, default = to_dict(c), to_dict(Config())
    rows = []
    for f in dataclasses.fields(Config):
        meaning, allowed = FIELD_DOCS.get(f.name, ("", ""))
        rows.append({"key": f.name, "value": d[f.name], "default": default[f.name],
                     "kind": FIELD_KINDS[f.name],
                     "allowed": _env_allowed() if allowed == "{env}" else allowed,
                     "meaning": meaning})
    return rows
