"""Property-based tests (hypothesis) of config validation, over the dataclass field table.

The ledger decides: for every field, values drawn from its own checks' boundary examples and from
every type are judged by the ledger's checks (`config.field_refusal`; the env registry's
`ENV_CHECKS` for env and physics): one it accepts validates (unless a named rule between fields
refuses it, with that rule's message), one it refuses raises a one-line `ConfigError` naming the
field and carrying the refusing check's allowed text.

Invalid values are also generated from each field's declared type (every field, including ones added
later): wrong types, None, NaN, negative integers, unparseable strings; plus known out-of-range values
of the current fields. All must raise a one-line `ConfigError` naming the field, as the commands
validate a config (`registry.check_config(config.from_dict(d))`). Valid configs (consistent horizon /
num_envs / minibatches / total_steps, any subset of the other fields) must be accepted and survive the
YAML and ``--set KEY=VALUE`` round trips unchanged.
"""

import dataclasses
import math
import string
import types

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_jax.core import config as cfg
from oc_jax.envs.registry import ENV_CHECKS, check_config, known_envs

FIELDS = {f.name: f.type for f in dataclasses.fields(cfg.Config)}
SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _parses_as_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


junk_text = st.text(string.ascii_letters + "_-/ ", min_size=1, max_size=12).map(lambda s: "zz" + s)
nonnumeric_text = st.text(max_size=12).filter(lambda s: not _parses_as_number(s))
containers = st.one_of(st.lists(st.integers(), min_size=1, max_size=3),
                       st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def wrong_values(kind: str) -> st.SearchStrategy:
    """Values of the wrong type, or always out of range, for a field declared as `kind`."""
    nothing = st.none()
    if kind == "int":
        return st.one_of(nothing, containers, nonnumeric_text, st.booleans(),
                         st.floats(allow_nan=True).filter(lambda v: not float(v).is_integer()),
                         st.integers(max_value=-1), st.integers(min_value=2**31))  # past int32
    if kind == "float":  # past what float32 holds: overflows to inf, or underflows to 0
        beyond_f32 = st.one_of(st.floats(min_value=3.5e38, allow_infinity=False),
                               st.floats(min_value=5e-324, max_value=1.1e-38))
        return st.one_of(nothing, containers, nonnumeric_text, st.booleans(), st.just(math.nan),
                         beyond_f32, beyond_f32.map(lambda v: -v))
    if kind == "bool":
        return st.one_of(nothing, containers, st.integers(min_value=2), st.floats(allow_nan=False),
                         junk_text)
    if kind == "str":
        return st.one_of(nothing, containers, st.integers(), st.floats(), st.booleans(), junk_text)
    if kind.startswith("tuple"):
        bad_item = st.one_of(st.booleans(), st.integers(max_value=0), junk_text,
                             st.floats(allow_nan=True).filter(lambda v: not float(v).is_integer()))
        return st.one_of(nothing, st.integers(), st.booleans(), st.lists(st.integers(), max_size=0),
                         st.lists(bad_item, min_size=1, max_size=3))
    if "|" in kind:  # a union such as `int | str` ("all" or a count): invalid for every member
        wrong = [containers, st.booleans(), st.integers(max_value=-1), junk_text]
        return st.one_of(*wrong if "None" in kind else [nothing, *wrong])  # `int | None`: None is valid
    raise AssertionError(f"no strategy for field type {kind!r}: extend wrong_values")


# Out-of-range values of the current fields (type-correct, so only the range check can catch them).
OUT_OF_RANGE = {
    "num_options": st.just(0), "total_steps": st.just(0), "num_envs": st.just(0),
    "horizon": st.just(0), "update_epochs": st.just(0), "num_minibatches": st.just(0),
    "episode_length": st.just(0), "iters_per_chunk": st.just(0), "num_seeds": st.just(0),
    "lr": st.one_of(st.floats(max_value=0.0), st.just(math.inf)),
    "epsilon": st.one_of(st.floats(max_value=-1e-9), st.floats(min_value=1.0 + 1e-9)),
    "gamma": st.one_of(st.floats(max_value=-1e-9), st.floats(min_value=1.0 + 1e-9)),
    "clip_eps": st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0)),
    "deliberation_cost": st.one_of(st.floats(max_value=-1e-9), st.just(math.inf)),
    "ent_coef": st.one_of(st.floats(max_value=-1e-9), st.just(math.inf)),
    "max_grad_norm": st.floats(max_value=0.0),
    "eta": st.sampled_from([math.inf, -math.inf]),
    "init_log_std": st.sampled_from([math.inf, -math.inf]),
    "host_step_timeout": st.one_of(st.floats(max_value=-1e-9), st.just(math.inf),
                                   st.floats(1e-300, 0.999), st.floats(86400.5, 1e300)),
    "activation": junk_text, "env": junk_text, "host_vector": junk_text, "physics": junk_text,
}


def assert_rejected_naming(d: dict, field: str) -> None:
    with pytest.raises(cfg.ConfigError) as e:
        check_config(cfg.from_dict(d))  # as every command validates a config
    msg = str(e.value)
    assert f"'{field}'" in msg and "\n" not in msg, msg


# --- the ledger decides -----------------------------------------------------------------------------
DEFAULTS = {f.name: f.default for f in dataclasses.fields(cfg.Config)}


def candidates(key: str) -> st.SearchStrategy:
    """Values to try on field `key`: its checks' own examples (at and across their boundaries, the
    registry's too for env / physics) and values of every type."""
    checks = (*cfg.field_checks(key), *([ENV_CHECKS[key]] if key in ENV_CHECKS else []))
    examples = [x for c in checks for x in c.examples]
    return st.one_of(st.sampled_from(examples), st.integers(), st.floats(), st.booleans(), st.none(),
                     st.text(max_size=8), st.lists(st.integers(-2, 70), max_size=3).map(tuple))


@pytest.mark.parametrize("key", list(cfg.LEDGER))
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_the_ledger_decides_every_field_value(key, data):
    value = data.draw(candidates(key), label=key)
    refused = cfg.field_refusal(key, value)
    if refused is not None:  # refused: one line naming the field, with the refusing check's text
        with pytest.raises(cfg.ConfigError) as e:
            cfg.Config(**{key: value})
        msg = str(e.value)
        assert msg.startswith(f"config field '{key}': must be {refused.allowed} (got "), msg
        assert "\n" not in msg
        return
    values = types.SimpleNamespace(**{**DEFAULTS, key: value})
    broken = [r for r in cfg.RULES if not r.ok(values)]
    if not broken:  # accepted, and no rule between fields refuses it: it validates and is kept
        c = cfg.Config(**{key: value})
        assert getattr(c, key) == value or key == "total_steps", (key, value)
        return
    with pytest.raises(cfg.ConfigError) as e:  # else the first rule it breaks speaks, by its field
        cfg.Config(**{key: value})
    assert str(e.value) == str(cfg.refuse(broken[0].field, getattr(values, broken[0].field),
                                          broken[0].text(values)))


@pytest.mark.parametrize("key", list(ENV_CHECKS))
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_the_registry_decides_the_env_fields(key, data):
    """env and physics: a name the config accepts is judged by the registry's check (with the
    default env, every engine name is one it runs on)."""
    value = data.draw(candidates(key), label=key)
    if cfg.field_refusal(key, value) is not None:
        return  # the config's own check refuses it (the test above)
    c = cfg.Config(**{key: value})
    if ENV_CHECKS[key](value):
        assert check_config(c) is c
        return
    with pytest.raises(cfg.ConfigError) as e:
        check_config(c)
    assert str(e.value).startswith(f"config field '{key}': must be {ENV_CHECKS[key].allowed} (got "), e.value


def test_every_check_accepts_and_refuses_some_of_its_examples():
    """The examples the checks carry cross their boundaries: each check accepts one and refuses one."""
    checks = [c for k in cfg.LEDGER for c in cfg.field_checks(k)] + list(ENV_CHECKS.values())
    for c in checks:
        verdicts = {c(x) for x in c.examples}
        assert verdicts == {True, False}, c.allowed


@pytest.mark.parametrize("field", sorted(FIELDS))
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_wrong_types_are_rejected_naming_the_field(field, data):
    assert_rejected_naming({field: data.draw(wrong_values(FIELDS[field]), label=field)}, field)


@pytest.mark.parametrize("field", sorted(OUT_OF_RANGE))
@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_out_of_range_values_are_rejected_naming_the_field(field, data):
    assert_rejected_naming({field: data.draw(OUT_OF_RANGE[field], label=field)}, field)


@SETTINGS
@given(key=st.text(string.ascii_lowercase + "_", min_size=1, max_size=20).filter(
    lambda k: k not in FIELDS))
def test_unknown_keys_are_rejected_naming_the_key(key):
    with pytest.raises(cfg.ConfigError, match=f"unknown config key '{key}'"):
        cfg.from_dict({key: 1})


@st.composite
def shapes(draw):
    """horizon = num_envs x rollout length; num_minibatches | horizon; total_steps >= horizon."""
    num_envs = draw(st.integers(1, 8))
    horizon = num_envs * draw(st.integers(1, 64))
    divisors = [d for d in range(1, horizon + 1) if horizon % d == 0]
    return {"num_envs": num_envs, "horizon": horizon,
            "num_minibatches": draw(st.sampled_from(divisors)),
            "total_steps": horizon * draw(st.integers(1, 50)) + draw(st.integers(0, horizon - 1))}


def f32(lo: float, hi: float) -> st.SearchStrategy:
    """Numbers the program can hold: float32, no float32 subnormals (validation refuses those)."""
    import numpy as np

    return st.floats(float(np.float32(lo)), float(np.float32(hi)), width=32, allow_subnormal=False)


unit = f32(0.0, 1.0)
VALID = {
    "env": st.sampled_from(list(known_envs()) + ["gym:Pendulum-v1", "pyflyt:QuadX-Waypoints-v4"]),
    "num_options": st.integers(1, 8), "update_epochs": st.integers(1, 20),
    "hidden_sizes": st.lists(st.integers(1, 256), min_size=1, max_size=3).map(tuple),
    "activation": st.sampled_from(cfg.ACTIVATIONS), "episode_length": st.integers(1, 10_000),
    "init_log_std": f32(-5.0, 2.0), "iters_per_chunk": st.integers(1, 20),
    "lr": f32(1e-7, 1.0), "epsilon": unit, "eta": f32(-1.0, 1.0),
    "deliberation_cost": f32(0.0, 1.0), "clip_eps": f32(1e-3, 0.999), "gamma": unit,
    "ent_coef": f32(0.0, 0.1), "max_grad_norm": st.one_of(f32(1e-3, 100.0), st.just(math.inf)),
    # seed + num_seeds - 1 must fit int32, so seeds stop 64 short of 2**31 - 1
    "seed": st.integers(0, 2**31 - 64), "num_seeds": st.integers(1, 64), "tensorboard": st.booleans(),
    "checkpoint_every": st.integers(0, 1000), "host_vector": st.sampled_from(cfg.HOST_VECTORS),
    "host_step_timeout": st.one_of(st.just(0.0), f32(1.0, 1e4)),
    "devices": st.one_of(st.just("all"), st.integers(1, 64)),
    "physics": st.just("auto"),  # every env takes auto; the engine rules: tests/test_tasks.py
}
VALID = {k: v for k, v in VALID.items() if k in FIELDS}  # fields added later keep their defaults


@st.composite
def valid_dicts(draw):
    d = draw(shapes())
    d.update(draw(st.fixed_dictionaries({}, optional=VALID)))
    return d


def _cli_value(v) -> str:
    v = list(v) if isinstance(v, tuple) else v
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


@SETTINGS
@given(d=valid_dicts())
def test_valid_configs_are_accepted_and_round_trip(d, tmp_path_factory):
    c = cfg.from_dict(d)
    for k, v in d.items():
        if k == "total_steps":  # rounded down to whole updates (and recorded so)
            v = v // c.horizon * c.horizon
        assert getattr(c, k) == (tuple(v) if k == "hidden_sizes" else v), k
    path = tmp_path_factory.mktemp("cfg") / "c.yaml"
    path.write_text(yaml.safe_dump(cfg.to_dict(c), sort_keys=False))
    assert cfg.load(path) == c
    assert cfg.from_dict(cfg.parse_overrides([f"{k}={_cli_value(v)}" for k, v in d.items()])) == c


def test_the_strategies_cover_the_field_table():
    """Every field has a wrong-type strategy; the range/valid tables name only existing fields."""
    for kind in set(FIELDS.values()):
        wrong_values(kind)
    assert set(OUT_OF_RANGE) <= set(FIELDS)
