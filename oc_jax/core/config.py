"""Run configuration as data: one frozen, validated `Config`, split into two parts for JAX.

`Config` holds every setting a run reads, loaded from YAML and `--set KEY=VALUE` overrides. It is the
config's one ledger: each field declares, once and next to it, its kind, its concern (`GROUPS`), what
it means and which values it takes --

    lr: float = _traced(3e-4, group=PPO, doc="Adam learning rate", check=positive())

-- and everything else is derived from those declarations: `FIELD_KINDS`, `TRACED_FIELDS`,
`TRACED_SWITCHES`, `HOST_FIELDS`, `HParams`, the validator and the field tables (`field_reference`,
docs/config.md, `oc-jax config`). A check (`Check`) is built by one constructor (`integer`,
`number`, `positive`, `at_least`, `in_range`, `one_of`, `boolean`, `name`, `int_list`, `exactly`,
`either`, `optional`) from one definition, so the allowed-values text the docs and the error show
and the test it applies cannot disagree. Rules between two or more fields are `Rule`s, named, in
the one list `RULES`, checked after every field's own check. To add a field: declare it with its
kind, group, doc and check (a field that lacks one is a TypeError at import); the docs table is then
regenerated (`python -m oc_jax.report.reference > docs/config.md`).

The kinds:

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

The dataclass keeps its field order (kind by kind): `HParams`' leaves follow the traced fields'
order, and config.yaml, checkpoints' metadata and `oc-jax config` list the keys in it; the tables
group the fields by concern.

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
so `total_steps`, every other count, and `seed + num_seeds - 1` are at most 2**31 - 1 (`INT32_MAX`);
every float field's value fits float32 (`FLOAT32`), the type it has inside the program.

Which env names exist and which physics engine each runs on is the env registry's to say
(`oc_jax.envs.registry.check_config`, which the commands call before anything is written): this
module checks only that `env` and `physics` are names, and imports no env module.

`total_steps` is a whole number of updates: a value that is not a multiple of `horizon` is rounded
down to one (`Config.total_steps` holds the rounded value, so config.yaml records the steps actually
run); `total_steps_note` gives the one-line notice the command line prints when that happens.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct

INT32_MAX = 2**31 - 1  # on-device step counters and seed indices are int32
INT32_MIN = -(2**31)
FLOAT32_MAX = float(np.finfo(np.float32).max)  # 3.4028235e38
FLOAT32_TINY = float(np.finfo(np.float32).tiny)  # 1.1754944e-38, the smallest normal float32
# a hung host step is told from a slow one after at least a second (below, every step of a busy
# machine "hangs" and the pool restarts forever), at most a day
MIN_STEP_TIMEOUT, MAX_STEP_TIMEOUT = 1.0, 86400.0


class ConfigError(ValueError):
    """A config value (or key) is invalid; the message is one line naming the field."""


# --- checks: a field's allowed values, as text and as a test, from one definition ----------------
@dataclasses.dataclass(frozen=True)
class Check:
    """The values a field takes: `allowed`, the text the docs table and every error message show
    ("a finite number > 0"), and `test`, value -> accepted. `examples` are values at and across
    its boundaries, accepted and refused, that the tests try (tests/test_config_props.py). Build
    one with a constructor below, so the text is made from what the test compares with."""

    allowed: str
    test: Callable[[Any], bool]
    examples: tuple[Any, ...] = ()

    def __call__(self, value: Any) -> bool:
        try:
            return bool(self.test(value))
        except (TypeError, ValueError, OverflowError):
            return False


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    """An int or a float, not a bool, not NaN."""
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and not (isinstance(v, float) and math.isnan(v)))


def _is_finite(v: Any) -> bool:
    return _is_number(v) and (isinstance(v, int) or math.isfinite(v))


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _unit(unit: str | None) -> str:
    return f" ({unit})" if unit else ""


_NOT_NUMBERS = (math.nan, True, "1", None)  # refused by every number check


def integer(lo: int, hi: int = INT32_MAX) -> Check:
    """An integer in [lo, hi] (not a bool, not a float)."""
    return Check(f"an integer in [{lo}, {hi}]", lambda v: _is_int(v) and lo <= v <= hi,
                 (lo, hi, lo + 1, lo - 1, hi + 1, lo + 0.5, True, str(lo), None, [lo]))


def number() -> Check:
    """Any finite number."""
    return Check("a finite number", _is_finite, (0, -1.5, 2.0, math.inf, -math.inf, *_NOT_NUMBERS))


def positive(inf: str | None = None) -> Check:
    """A number > 0: finite, unless `inf` says what inf means ("disables clipping")."""
    if inf is None:
        return Check("a finite number > 0", lambda v: _is_finite(v) and v > 0,
                     (1e-3, 1, 0.0, -1e-3, math.inf, *_NOT_NUMBERS))
    return Check(f"a number > 0 (inf {inf})", lambda v: _is_number(v) and v > 0,
                 (1e-3, math.inf, 0.0, -1.0, -math.inf, *_NOT_NUMBERS))


def at_least(lo: float, unit: str | None = None) -> Check:
    """A finite number >= lo (`unit`: what it counts, shown after the range)."""
    return Check(f"a finite number >= {_num(lo)}{_unit(unit)}", lambda v: _is_finite(v) and v >= lo,
                 (lo, lo + 1, math.nextafter(lo, -math.inf), math.inf, *_NOT_NUMBERS))


def in_range(lo: float, hi: float, closed: str = "[]", unit: str | None = None) -> Check:
    """A number between lo and hi; `closed`: "[]", "[)", "(]" or "()" (which ends are allowed)."""
    lo_in, hi_in = closed[0] == "[", closed[1] == "]"

    def test(v: Any) -> bool:
        return _is_number(v) and (lo <= v if lo_in else lo < v) and (v <= hi if hi_in else v < hi)

    return Check(f"a number in {closed[0]}{_num(lo)}, {_num(hi)}{closed[1]}{_unit(unit)}", test,
                 (lo, hi, (lo + hi) / 2, math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf),
                  math.nextafter(lo, math.inf), math.nextafter(hi, -math.inf), *_NOT_NUMBERS))


def one_of(*choices: str) -> Check:
    """One of the names `choices`."""
    return Check(f"one of {', '.join(choices)}", lambda v: isinstance(v, str) and v in choices,
                 (*choices, choices[0].upper(), "", 1, None))


def boolean() -> Check:
    """true or false (a bool, not 0 / 1)."""
    return Check("true or false", lambda v: isinstance(v, bool), (True, False, 0, 1, "yes", None))


def name(what: str) -> Check:
    """A non-empty string naming `what` (`what` says where the names are listed)."""
    return Check(f"{what}: a non-empty string", lambda v: isinstance(v, str) and v != "",
                 ("x", "", 1, None, ["x"]))


def int_list(lo: int, hi: int = INT32_MAX) -> Check:
    """A non-empty list (or tuple) of integers in [lo, hi]."""
    item = integer(lo, hi)
    return Check(f"a non-empty list of integers in [{lo}, {hi}]",
                 lambda v: isinstance(v, (list, tuple)) and len(v) >= 1 and all(item(x) for x in v),
                 ((lo,), (hi, lo), (), (lo - 1,), (hi + 1,), (lo, True), (lo + 0.5,), lo, None))


def exactly(value: Any, note: str) -> Check:
    """The one value `value` (`note`: what it means, e.g. "off")."""
    shown = repr(value) if isinstance(value, str) else _num(value)

    def test(v: Any) -> bool:
        if isinstance(value, str):
            return v == value
        return _is_number(v) and v == value

    return Check(f"{shown} ({note})", test, (value, False if value == 0 else None))


def either(*checks: Check) -> Check:
    """A value one of `checks` accepts."""
    return Check(" or ".join(c.allowed for c in checks), lambda v: any(c(v) for c in checks),
                 tuple(x for c in checks for x in c.examples))


def optional(check: Check) -> Check:
    """Unset (None; YAML null) or a value `check` accepts."""
    return Check(f"unset (null) or {check.allowed}", lambda v: v is None or check(v),
                 (None, *check.examples))


# every number of a float field is float32 inside the program: a finite value must be 0 or a normal
# float32 (lr=1e39 would overflow to inf, lr=1e-46 underflow to 0); every int field's, int32
FLOAT32 = Check(f"0 or a number float32 can hold, {FLOAT32_TINY:.8g} <= |x| <= {FLOAT32_MAX:.8g}",
                lambda v: _is_number(v) and (v == 0 or abs(v) == math.inf
                                             or FLOAT32_TINY <= abs(v) <= FLOAT32_MAX),
                (0.0, 1.0, FLOAT32_MAX, FLOAT32_TINY, 3.5e38, -3.5e38, 1e-39, 1e-46, math.inf))
INT32 = integer(INT32_MIN, INT32_MAX)


@dataclasses.dataclass(frozen=True)
class Rule:
    """A rule between fields, checked after every field's own check: `ok(config)` says whether it
    holds; when it does not, the error names `field` and `allowed`, whose `{key}` parts take the
    config's values ("a multiple of num_envs={num_envs}" -> "a multiple of num_envs=8"; the docs
    table shows it without them: "a multiple of num_envs")."""

    name: str
    field: str
    allowed: str
    ok: Callable[[Any], bool]

    def text(self, c: Any = None) -> str:
        """The allowed values: with `c`'s values, or (None) as the docs show them."""
        if c is None:
            return re.sub(r"=?\{\w+\}", "", self.allowed)
        return re.sub(r"\{(\w+)\}", lambda m: str(getattr(c, m.group(1))), self.allowed)


def refuse(field: str, value: Any, allowed: str) -> ConfigError:
    """The one-line error for `field`'s `value`, which must be `allowed`."""
    shown = list(value) if isinstance(value, tuple) else value
    return ConfigError(f"config field '{field}': must be {allowed} (got {shown!r})")


def require(field: str, value: Any, check: Check) -> None:
    """`value` of `field` passes `check` (ConfigError naming the field and `check.allowed` if not)."""
    if not check(value):
        raise refuse(field, value, check.allowed)


def check_rules(c: Any, rules: Iterable[Rule]) -> None:
    """Every rule of `rules` holds for `c` (ConfigError for the first that does not)."""
    for rule in rules:
        if not rule.ok(c):
            raise refuse(rule.field, getattr(c, rule.field), rule.text(c))


# --- the ledger -------------------------------------------------------------------------------------
STATIC, TRACED, HOST = "static", "traced", "host"  # the three kinds of a Config field
# the concerns, in the order the tables list them: group -> its heading
ENV, RUN, NETWORK, PPO, OPTIONS, REMEDIES, HOST_ENVS = (
    "env", "run", "network", "ppo", "options", "remedies", "host envs")
GROUPS = {ENV: "Environment and physics", RUN: "Run: length, seeds, devices and output",
          NETWORK: "Networks", PPO: "PPO and the optimiser", OPTIONS: "Options",
          REMEDIES: "Collapse remedies (beyond the paper; off by default, docs/algorithm.md)",
          HOST_ENVS: "Host envs (gym:<id> / pyflyt:<id>)"}


def _field(kind: str, default: Any, group: str, doc: str, check: Check) -> Any:
    return dataclasses.field(default=default, metadata={"kind": kind, "group": group, "doc": doc,
                                                        "check": check})


def _static(default: Any, *, group: str, doc: str, check: Check) -> Any:
    """A static field: shapes or program structure, read from the hashable Config (recompiles)."""
    return _field(STATIC, default, group, doc, check)


def _traced(default: Any, *, group: str, doc: str, check: Check) -> Any:
    """A traced field: a leaf of `HParams`, an array inside the program (float32; bool switches)."""
    return _field(TRACED, default, group, doc, check)


def _host(default: Any, *, group: str, doc: str, check: Check) -> Any:
    """A host field: read only by the host shell."""
    return _field(HOST, default, group, doc, check)


ACTIVATIONS = ("tanh", "relu", "elu", "gelu")
ALGOS = ("oc", "ppo")
OPTION_POLICIES = ("epsilon_greedy", "softmax")
ADVANTAGES = ("one_step", "gae")
HOST_VECTORS = ("sync", "async")
_COUNT = integer(1)


@dataclasses.dataclass(frozen=True)
class Config:
    # --- static: shapes and program structure -------------------------------------------------
    env: str = _static("InvertedPendulum-v5", group=ENV, check=name("an env name (oc-jax envs lists them)"),
                       doc="environment: a device (MJX) env name, or a host env gym:<gymnasium id> / "
                           "pyflyt:<PyFlyt id>")
    num_options: int = _static(2, group=OPTIONS, check=_COUNT,
                               doc="number of active options (1 with algo: ppo)")
    total_steps: int = _static(150_000, group=RUN, check=_COUNT,
                               doc="env steps per seed (rounded down to a multiple of horizon)")
    num_envs: int = _static(8, group=RUN, check=_COUNT, doc="parallel envs per seed")
    horizon: int = _static(2048, group=PPO, check=_COUNT,
                           doc="env steps per update per seed, across its envs (the paper's T)")
    update_epochs: int = _static(10, group=PPO, check=_COUNT, doc="epochs over each rollout (K)")
    num_minibatches: int = _static(32, group=PPO, check=_COUNT, doc="minibatches per epoch (M)")
    hidden_sizes: tuple[int, ...] = _static((64, 64), group=NETWORK, check=int_list(1),
                                            doc="hidden layer widths of every network, e.g. [64, 64]")
    activation: str = _static("tanh", group=NETWORK, check=one_of(*ACTIVATIONS),
                              doc="hidden-layer activation")
    episode_length: int = _static(1000, group=ENV, check=_COUNT,
                                  doc="time limit: steps before an episode is truncated")
    init_log_std: float = _static(0.0, group=NETWORK, check=number(),
                                  doc="initial log standard deviation of the Gaussian intra-option policies")
    iters_per_chunk: int = _static(5, group=RUN, check=_COUNT,
                                   doc="updates per compiled host-loop chunk (the largest divisor of the "
                                       "update count <= this is used)")
    algo: str = _static("oc", group=OPTIONS, check=one_of(*ALGOS),
                        doc="oc: option-critic; ppo: PPO = one option that never terminates (no "
                            "termination net)")
    option_policy: str = _static("epsilon_greedy", group=OPTIONS, check=one_of(*OPTION_POLICIES),
                                 doc="policy over options: epsilon_greedy (the paper) or softmax (PPOC)")
    advantage: str = _static("one_step", group=PPO, check=one_of(*ADVANTAGES),
                             doc="one_step: Q_U - Q (the paper); gae: lambda-returns (PPOC / PPO)")
    reset_pool: bool = _static(False, group=ENV, check=boolean(),
                               doc="device envs: auto-reset states drawn once per rollout, not every step")
    max_options: int | None = _static(None, group=OPTIONS, check=optional(_COUNT),
                                      doc="pads the option axis: its width (option_width) when set (>= "
                                          "num_options), and num_options is traced, so 1-, 2- and "
                                          "4-option agents share one program (docs/sweeps.md)")
    physics: str = _static("auto", group=ENV, check=name("an engine name (auto, or one oc-jax envs lists)"),
                           doc="MuJoCo envs: the physics engine; auto: native on a CPU device, mjx "
                               "elsewhere; native: MuJoCo's C engine through a callback (CPU only); "
                               "mjx: MJX (brax ports: mjx only)")
    interest: bool = _static(False, group=REMEDIES, check=boolean(),
                             doc="interest functions I_w(s) in (0, 1) that reweight the policy over "
                                 "options, pi_I(w|s) ~ I_w(s) pi_Omega(w|s), learned by the interest "
                                 "gradient (Khetarpal et al. 2020; docs/options.md)")
    diagnostics: bool = _static(False, group=RUN, check=boolean(),
                                doc="log the collapse diagnostics every update: per-option advantage "
                                    "scale, termination and usage by value region, non-greedy picks, "
                                    "Q_Omega gap (diag/* metrics; docs/options.md)")
    # --- traced: hyper-parameters (HParams, in this order) ------------------------------------
    lr: float = _traced(3e-4, group=PPO, check=positive(), doc="Adam learning rate")
    epsilon: float = _traced(0.15, group=OPTIONS, check=in_range(0.0, 1.0),
                             doc="epsilon of the epsilon-greedy policy over options")
    eta: float = _traced(0.01, group=OPTIONS, check=number(), doc="termination margin, eq. (2)")
    deliberation_cost: float = _traced(0.0, group=OPTIONS, check=at_least(0.0),
                                       doc="c, charged on option termination (r_hat = r - c)")
    clip_eps: float = _traced(0.2, group=PPO, check=in_range(0.0, 1.0, "()"),
                              doc="PPO clip range, eq. (3) (and of the clipped value loss)")
    gamma: float = _traced(0.99, group=PPO, check=in_range(0.0, 1.0), doc="discount")
    ent_coef: float = _traced(0.0, group=PPO, check=at_least(0.0), doc="intra-option entropy bonus")
    max_grad_norm: float = _traced(0.5, group=PPO, check=positive(inf="disables clipping"),
                                   doc="gradient-norm clip per network and option (or global, "
                                       "global_grad_clip)")
    gae_lambda: float = _traced(0.95, group=PPO, check=in_range(0.0, 1.0),
                                doc="lambda of the lambda-returns (advantage: gae); 0 gives one_step")
    vf_coef: float = _traced(1.0, group=PPO, check=at_least(0.0),
                             doc="critic loss weight (matters with global_grad_clip; PPO uses 0.5)")
    option_ent_coef: float = _traced(0.01, group=OPTIONS, check=at_least(0.0),
                                     doc="entropy bonus of the softmax policy over options")
    option_ent_floor: float = _traced(0.0, group=REMEDIES, check=at_least(0.0, unit="nats"),
                                      doc="h_min: hinge penalty coef * max(0, h_min - H(pi_Omega(.|s'))) "
                                          "on the policy over options' entropy (softmax or interest; 0: off)")
    option_ent_floor_coef: float = _traced(1.0, group=REMEDIES, check=at_least(0.0),
                                           doc="weight of the option-entropy floor's hinge")
    diversity_coef: float = _traced(0.0, group=REMEDIES, check=in_range(0.0, 1.0),
                                    doc="tau of the Diversity-Enriched Option-Critic reward (1 - tau) r + "
                                        "tau D(s), D = mean pairwise KL between the options' action "
                                        "distributions (0: off)")
    beta_floor: float = _traced(0.0, group=REMEDIES, check=in_range(0.0, 1.0, "[)"),
                                doc="b: minimum termination probability; every option terminates with "
                                    "probability b + (1 - b) beta_w(s'), in acting, the targets and the "
                                    "termination loss (0: off)")
    beta_target_duration: float = _traced(0.0, group=REMEDIES,
                                          check=either(exactly(0, "off"), at_least(1.0, unit="steps")),
                                          doc="D: termination rate prior, beta_reg_coef * KL(Bernoulli(mean "
                                              "beta_w) || Bernoulli(1/D)) per option over its live arrivals "
                                              "(a geometric duration of mean D has beta = 1/D; 0: off)")
    beta_reg_coef: float = _traced(1.0, group=REMEDIES, check=at_least(0.0),
                                   doc="weight of the termination rate prior (beta_target_duration)")
    normalize_obs: bool = _traced(False, group=PPO, check=boolean(),
                                  doc="running mean/std observation normalisation (clipped to +-10)")
    normalize_reward: bool = _traced(False, group=PPO, check=boolean(),
                                     doc="scale rewards by the running std of the discounted return")
    normalize_advantage: bool = _traced(False, group=PPO, check=boolean(),
                                        doc="per-minibatch advantage standardisation")
    clip_value_loss: bool = _traced(False, group=PPO, check=boolean(),
                                    doc="PPO's clipped value loss (clip range clip_eps)")
    global_grad_clip: bool = _traced(False, group=PPO, check=boolean(),
                                     doc="one gradient norm over all networks and options (PPO)")
    anneal_lr: bool = _traced(False, group=PPO, check=boolean(),
                              doc="linear decay of lr to 0 over the run (CleanRL)")
    anneal_eta: bool = _traced(False, group=REMEDIES, check=boolean(),
                               doc="linear decay of the termination margin eta to 0 over the run (eq. 2's "
                                   "margin at update i is eta (1 - i / updates))")
    # --- host ------------------------------------------------------------------------------------
    seed: int = _host(0, group=RUN, check=integer(0),
                      doc="first seed (seeds are seed .. seed + num_seeds - 1)")
    num_seeds: int = _host(1, group=RUN, check=_COUNT, doc="seeds, vmapped in one compiled program")
    tensorboard: bool = _host(False, group=RUN, check=boolean(), doc="also write TensorBoard event files")
    checkpoint_every: int = _host(10, group=RUN, check=integer(0),
                                  doc="chunks between checkpoints (0: only at the end)")
    devices: int | str = _host("all", group=RUN, check=either(exactly("all", "every device"), _COUNT),
                               doc="devices to shard seeds and envs over")
    host_vector: str = _host("sync", group=HOST_ENVS, check=one_of(*HOST_VECTORS),
                             doc="gymnasium vector env: sync, or async (worker processes)")
    host_step_timeout: float = _host(60.0, group=HOST_ENVS, doc="async: seconds before a step counts as hung",
                                     check=either(exactly(0, "no timeout"), in_range(
                                         MIN_STEP_TIMEOUT, MAX_STEP_TIMEOUT, unit="seconds")))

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


# --- rules between fields: each named, each one line, checked in this order after the fields' own
# checks (so every value has its type here) -------------------------------------------------------
def _ppo_or(c: Any, ok: bool) -> bool:
    return c.algo != "ppo" or ok


RULES: tuple[Rule, ...] = (
    Rule("max_options_covers_num_options", "max_options",
         "unset (null) or an integer >= num_options={num_options}",
         lambda c: c.max_options is None or c.max_options >= c.num_options),
    Rule("seed_indices_fit_int32", "seed", f"<= {INT32_MAX} - (num_seeds - 1) (seed indices are int32)",
         lambda c: c.seed + c.num_seeds - 1 <= INT32_MAX),
    Rule("env_indices_fit_int32", "num_envs",
         f"<= {INT32_MAX} // num_seeds={{num_seeds}} (env indices are int32)",
         lambda c: c.num_seeds * c.num_envs <= INT32_MAX),
    Rule("horizon_splits_over_the_envs", "horizon",
         "a multiple of num_envs={num_envs} (horizon = num_envs x rollout length)",
         lambda c: c.horizon % c.num_envs == 0),
    Rule("minibatches_split_the_horizon", "num_minibatches", "a divisor of horizon={horizon}",
         lambda c: c.horizon % c.num_minibatches == 0),
    Rule("at_least_one_update", "total_steps", ">= horizon={horizon}",
         lambda c: c.total_steps >= c.horizon),
    Rule("ppo_has_one_option", "num_options", "1 with algo: ppo (PPO is the one-option agent)",
         lambda c: _ppo_or(c, c.num_options == 1)),
    Rule("ppo_is_not_padded", "max_options", "unset or 1 with algo: ppo",
         lambda c: _ppo_or(c, c.max_options in (None, 1))),
    Rule("ppo_chooses_no_option", "option_policy",
         "epsilon_greedy with algo: ppo (one option: nothing to choose)",
         lambda c: _ppo_or(c, c.option_policy == "epsilon_greedy")),
    Rule("ppo_has_no_beta_floor", "beta_floor", "0 with algo: ppo (no termination network)",
         lambda c: _ppo_or(c, c.beta_floor == 0.0)),
    Rule("ppo_has_no_duration_prior", "beta_target_duration", "0 with algo: ppo (no termination network)",
         lambda c: _ppo_or(c, c.beta_target_duration == 0.0)),
    Rule("ppo_has_no_interest", "interest", "false with algo: ppo (one option: nothing to choose)",
         lambda c: _ppo_or(c, not c.interest)),
)


# --- derived from the declarations ------------------------------------------------------------------
def _ledger() -> dict[str, dataclasses.Field]:
    fields = {}
    for f in dataclasses.fields(Config):
        if f.metadata.get("kind") not in (STATIC, TRACED, HOST):
            raise TypeError(f"Config field '{f.name}' declares no kind: write "
                            f"`{f.name}: {f.type} = _static(...)`, `_traced(...)` or `_host(...)`")
        if (f.metadata.get("group") not in GROUPS or not f.metadata.get("doc")
                or not isinstance(f.metadata.get("check"), Check)):
            raise TypeError(f"Config field '{f.name}' must declare its group (one of {', '.join(GROUPS)}), "
                            "doc and check: `_static(default, group=..., doc=..., check=...)`")
        fields[f.name] = f
    for rule in RULES:
        if rule.field not in fields:
            raise TypeError(f"rule '{rule.name}' names no Config field ('{rule.field}')")
    return fields


LEDGER = _ledger()  # key -> its dataclass field (metadata: kind, group, doc, check), in Config order
_FIELD_TYPES = {k: f.type for k, f in LEDGER.items()}
FIELD_KINDS = {k: f.metadata["kind"] for k, f in LEDGER.items()}  # key -> static / traced / host
TRACED_FIELDS = tuple(k for k, kind in FIELD_KINDS.items() if kind == TRACED)
TRACED_SWITCHES = tuple(k for k in TRACED_FIELDS if _FIELD_TYPES[k] == "bool")  # bool leaves
HOST_FIELDS = tuple(k for k, kind in FIELD_KINDS.items() if kind == HOST)


def field_checks(key: str) -> tuple[Check, ...]:
    """The checks of field `key`, in the order they apply: its own, then the range of the type its
    value has inside the program (a float field: `FLOAT32`; an int field: `INT32`)."""
    own, t = LEDGER[key].metadata["check"], _FIELD_TYPES[key]
    return (own, FLOAT32) if t == "float" else (own, INT32) if t == "int" else (own,)


def field_refusal(key: str, value: Any) -> Check | None:
    """The first check of field `key` that refuses `value` (None: every one accepts it)."""
    return next((c for c in field_checks(key) if not c(value)), None)


def _hparams_class() -> type:
    fields = {k: "jax.Array" for k in (*TRACED_FIELDS, "num_options")}
    doc = ("Traced hyper-parameters, one leaf per traced Config field (in Config order: "
           f"{', '.join(TRACED_FIELDS)}), then `num_options`, the active option count (int32; read "
           "only when the option axis is padded). Numbers are float32, the switches "
           f"({', '.join(TRACED_SWITCHES)}) bool; each leaf is a scalar, or [n] when vmapped.")
    return struct.dataclass(type("HParams", (), {"__annotations__": fields, "__doc__": doc,
                                                 "__module__": __name__, "__qualname__": "HParams"}))


HParams = _hparams_class()  # derived from the field kinds, so a traced field is declared once


def _validate(c: Config) -> None:
    """Every field's own checks (`field_checks`, in Config order), then the rules between fields
    (`RULES`); the first that fails raises ConfigError."""
    for key in LEDGER:
        value = getattr(c, key)
        refused = field_refusal(key, value)
        if refused is not None:
            raise refuse(key, value, refused.allowed)
    check_rules(c, RULES)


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
    a string, which the field's check then accepts or refuses). A key given twice takes its last value
    (so a later `--set` overrides an earlier one)."""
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


# --- reference: what each key means and which values it takes, from the ledger (data for `oc-jax
# config` and docs/config.md, oc_jax/report/reference.py) ----------------------------------------------
def field_allowed(key: str, checks: Mapping[str, Check] | None = None, rules: Iterable[Rule] = ()) -> str:
    """The allowed values of field `key` as the tables show them: its own check's text (or the one
    `checks` gives it: the env registry's for env and physics), then each rule that names it
    (`RULES`, then `rules`), without the config's values."""
    own = (checks or {}).get(key, LEDGER[key].metadata["check"])
    return "; ".join([own.allowed, *(r.text() for r in (*RULES, *rules) if r.field == key)])


def field_reference(c: Config | None = None, checks: Mapping[str, Check] | None = None,
                    rules: Iterable[Rule] = ()) -> list[dict[str, Any]]:
    """One row per config key, in `Config` order: key, value (of `c`, default `Config()`), default,
    kind (static / traced / host), group (`GROUPS`), allowed values (`field_allowed`; `checks` and
    `rules`: those another layer adds, the env registry's) and meaning (the field's doc)."""
    c = c if c is not None else Config()
    d, default, rules = to_dict(c), to_dict(Config()), tuple(rules)
    return [{"key": k, "value": d[k], "default": default[k], "kind": f.metadata["kind"],
             "group": f.metadata["group"], "allowed": field_allowed(k, checks, rules),
             "meaning": f.metadata["doc"]} for k, f in LEDGER.items()]
