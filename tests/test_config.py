"""Config validation, overrides, YAML loading, and the CLI's one-line errors."""

import subprocess
import sys
from pathlib import Path

import pytest

from oc_jax.cli import main
from oc_jax.core import config as cfg
from oc_jax.envs.registry import check_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("key, value, match", [
    ("num_options", 0, r"num_options.*integer in \[1, 2147483647\]"),
    ("lr", 0.0, "'lr'.*> 0"),
    ("lr", -1e-3, "'lr'.*> 0"),
    ("epsilon", 1.5, r"'epsilon'.*\[0, 1\]"),
    ("horizon", 1001, "'horizon'.*multiple of num_envs=8"),
    ("num_minibatches", 7, "'num_minibatches'.*divisor of horizon"),
    ("env", "cartpole", "'env'.*inverted_pendulum"),
    ("activation", "swish", "'activation'.*tanh"),
    ("gamma", "high", "'gamma'.*number"),
    ("total_steps", 100, "'total_steps'.*>= horizon"),
])
def test_invalid_values_name_the_field(key, value, match):
    """As the commands check a config: the config's own checks, then the env registry's (env)."""
    with pytest.raises(cfg.ConfigError, match=match) as e:
        check_config(cfg.from_dict({key: value}))
    assert "\n" not in str(e.value)


def test_unknown_key_is_rejected():
    with pytest.raises(cfg.ConfigError, match="unknown config key 'learning_rate'"):
        cfg.from_dict({"learning_rate": 1e-3})


def test_paper_configs_load_with_overrides():
    c = cfg.load(ROOT / "configs/walker2d.yaml", cfg.parse_overrides(["num_options=4"]))
    assert (c.env, c.num_options, c.lr, c.epsilon, c.horizon, c.total_steps) == (
        "Walker2d-v5", 4, 1e-4, 0.15, 5000, 500_000)
    assert c.rollout_length * c.num_envs == c.horizon
    assert c.num_iterations % c.chunk_iterations == 0
    c = cfg.load(ROOT / "configs/inverted_pendulum.yaml")
    assert c.env == "InvertedPendulum-v5"
    assert cfg.load(ROOT / "configs/default.yaml") == cfg.Config()


def test_overrides_are_typed():
    o = cfg.parse_overrides(["lr=1e-4", "num_options=4", "hidden_sizes=[32,32]", "tensorboard=true"])
    c = cfg.from_dict(o)
    assert c.lr == 1e-4 and c.num_options == 4 and c.hidden_sizes == (32, 32) and c.tensorboard


def test_chunk_iterations_divide_the_run():
    c = cfg.Config(total_steps=2048 * 7, iters_per_chunk=5)
    assert c.chunk_iterations == 1 or c.num_iterations % c.chunk_iterations == 0


@pytest.mark.parametrize("argv, match", [
    (["train", "--set", "lr=-1"], "config field 'lr'"),
    (["train", "--set", "env=nope"], "config field 'env'"),
    (["train", "--set", "foo=1"], "unknown config key 'foo'"),
    (["train", "--config", "missing.yaml"], "config file 'missing.yaml': not found"),
])
def test_cli_errors_are_one_line(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("oc-jax: error:") and match in err and "\n" not in err


def test_cli_refuses_to_overwrite_a_run_folder(tmp_path):
    (tmp_path / "keep.txt").write_text("precious")
    r = subprocess.run([sys.executable, "-m", "oc_jax", "train", "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "already exists" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "keep.txt").read_text() == "precious"


def test_replace_revalidates_and_field_kinds_cover_every_field():
    c = cfg.Config()
    assert c.replace(num_options=4).num_options == 4
    with pytest.raises(cfg.ConfigError, match="'epsilon'"):
        c.replace(epsilon=-0.1)
    kinds = cfg.FIELD_KINDS
    assert kinds["num_options"] == "static" and kinds["lr"] == "traced" and kinds["seed"] == "host"
    assert set(k for k, v in kinds.items() if v == "traced") == set(cfg.TRACED_FIELDS)


def test_total_steps_is_rounded_to_whole_updates_and_the_notice_says_so():
    c = cfg.from_dict({"total_steps": 150_000, "horizon": 2048})
    assert c.total_steps == 149_504 == c.num_iterations * c.horizon  # what runs is what is recorded
    assert cfg.to_dict(c)["total_steps"] == 149_504 and cfg.from_dict(cfg.to_dict(c)) == c
    note = cfg.total_steps_note(150_000, c)
    assert "rounded down to 149504 (73 updates)" in note and "\n" not in note
    assert cfg.total_steps_note(149_504, c) is None


@pytest.mark.parametrize("d, field", [
    ({"total_steps": 10**15}, "total_steps"), ({"episode_length": 2**31}, "episode_length"),
    ({"seed": 2**31 - 1, "num_seeds": 2}, "seed"), ({"hidden_sizes": [2**31]}, "hidden_sizes"),
    ({"num_envs": 2**16, "horizon": 2**16, "num_minibatches": 1, "num_seeds": 2**16}, "num_envs"),
])
def test_sizes_that_would_overflow_int32_counters_are_rejected(d, field):
    with pytest.raises(cfg.ConfigError, match=f"'{field}'"):
        cfg.from_dict(d)


def test_each_field_declares_its_kind_and_hparams_follow_from_the_declarations():
    import dataclasses

    import jax.numpy as jnp

    kinds = {f.name: f.metadata.get("kind") for f in dataclasses.fields(cfg.Config)}
    assert kinds == cfg.FIELD_KINDS and set(kinds.values()) == {"static", "traced", "host"}
    assert [f.name for f in dataclasses.fields(cfg.HParams)] == [*cfg.TRACED_FIELDS, "num_options"]
    c = cfg.Config()
    assert set(cfg.TRACED_SWITCHES) == {k for k in cfg.TRACED_FIELDS if isinstance(getattr(c, k), bool)}
    hp = c.replace(normalize_obs=True, num_options=3, max_options=4).hparams()
    assert all(getattr(hp, k).dtype == jnp.bool_ for k in cfg.TRACED_SWITCHES)  # switches: bool
    assert bool(hp.normalize_obs) and not bool(hp.anneal_lr)
    assert hp.num_options.dtype == jnp.int32 and int(hp.num_options) == 3 and hp.lr.dtype == jnp.float32
    assert c.replace(max_options=4).option_width == 4 and c.option_width == c.num_options
