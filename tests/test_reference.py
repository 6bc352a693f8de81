"""`oc-jax envs` / `oc-jax config` listings and docs/config.md, all generated from the code's data;
built-in configs and sweep specs found by name from any directory."""

import dataclasses
import re
from pathlib import Path

import pytest

from oc_jax import cli
from oc_jax.core import config as cfg
from oc_jax.envs.brax_ports import BRAX_ENVS
from oc_jax.envs.registry import ENV_CHECKS, ENV_RULES
from oc_jax.report import reference
from oc_jax.run import sweep_spec

ROOT = Path(__file__).resolve().parents[1]


def test_every_config_field_is_documented_from_the_ledger():
    fields = [f.name for f in dataclasses.fields(cfg.Config)]
    assert list(cfg.LEDGER) == fields  # every field, in the dataclass's order
    for f in dataclasses.fields(cfg.Config):
        assert f.metadata["doc"] and f.metadata["group"] in cfg.GROUPS, f.name
        assert isinstance(f.metadata["check"], cfg.Check) and f.metadata["check"].allowed, f.name
    rows = reference.field_rows(cfg.load("hopper"))
    assert [r["key"] for r in rows] == fields
    env = rows[0]
    assert env["value"] == "Hopper-v5" and env["default"] == "InvertedPendulum-v5"
    assert "ant" in env["allowed"] and "Ant-v5" in env["allowed"]  # the registry's names
    for r in rows:  # the ledger's doc, and its check's text first (the registry's for env / physics)
        assert r["meaning"] == cfg.LEDGER[r["key"]].metadata["doc"]
        own = ENV_CHECKS.get(r["key"], cfg.LEDGER[r["key"]].metadata["check"])
        assert r["allowed"].startswith(own.allowed) and "{" not in r["allowed"], r
    for rule in (*cfg.RULES, *ENV_RULES):  # every rule between fields shows on the field it names
        assert rule.text() in next(r["allowed"] for r in rows if r["key"] == rule.field), rule.name


def test_docs_config_md_is_generated_and_current():
    assert (ROOT / "docs" / "config.md").read_text() == reference.config_markdown(), \
        "regenerate: python -m oc_jax.report.reference > docs/config.md"


def _md_rows(text: str) -> dict[str, tuple[str, list[str]]]:
    """docs/config.md's table rows: key -> (the heading above it, its cells)."""
    rows, heading = {}, None
    for line in text.splitlines():
        if line.startswith("## "):
            heading = line[3:]
        elif line.startswith("| `"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[cells[0].strip("`")] = (heading, cells)
    return rows


def test_the_docs_table_lists_every_field_with_its_doc_under_its_group():
    """docs/config.md (generated) has one row per field, under its group's heading, with the
    ledger's doc as its meaning and the ledger's allowed text (the registry's for env / physics)."""
    rows = _md_rows((ROOT / "docs" / "config.md").read_text())
    assert set(rows) == set(cfg.LEDGER)
    for key, f in cfg.LEDGER.items():
        heading, (_, default, kind, allowed, meaning) = rows[key]
        assert heading == cfg.GROUPS[f.metadata["group"]] and kind == f.metadata["kind"], key
        plain = [c.replace("\\<", "<").replace("\\|", "|") for c in (allowed, meaning)]
        assert plain[1] == f.metadata["doc"], key
        assert plain[0].startswith(ENV_CHECKS.get(key, f.metadata["check"]).allowed), key


def test_envs_lists_device_envs_with_sizes_and_host_prefixes(capsys):
    assert cli.main(["envs"]) == 0
    out = capsys.readouterr().out
    for name, (obs, act) in BRAX_ENVS.items():
        assert any(line.split()[:3] == [name, str(obs), str(act)] for line in out.splitlines()), name
    assert "gym:<gymnasium id>" in out and "pyflyt:<PyFlyt id>" in out and "ppo_hopper" in out


def test_config_by_builtin_name_from_an_empty_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["config", "--config", "ppo_hopper", "--set", "lr=1e-3"]) == 0
    out = capsys.readouterr().out.splitlines()
    row = {line.split()[0]: line for line in out[2:] if line.strip() and not line.startswith("*")}
    assert row["env"].split()[1] == "*Hopper-v5" and row["algo"].split()[1] == "*ppo"
    assert row["lr"].split()[1:3] == ["*0.001", "traced"] and row["seed"].split()[1:3] == ["0", "host"]
    assert cfg.load("hopper.yaml") == cfg.load(ROOT / "configs" / "hopper.yaml")
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_unknown_config_name_exits_2_naming_the_builtin_ones(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["config", "--config", "hoper"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'hoper'" in err and "hopper" in err and "ppo_ant" in err
    with pytest.raises(cfg.ConfigError, match="not found$"):
        cfg.load("no/such/file.yaml")


def test_sweep_spec_by_name_and_config_relative_to_the_spec(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = sweep_spec.make_spec("figure1_walker2d_small")  # a built-in spec; its config: a built-in name
    assert spec.base["env"] == "Walker2d-v5" and spec.grid["num_options"] == [1, 2, 4]
    d = tmp_path / "specs"
    d.mkdir()
    (d / "base.yaml").write_text("env: hopper\ntotal_steps: 4096\n")
    (d / "s.yaml").write_text("config: base.yaml\noptions: [1, 2]\n")
    monkeypatch.chdir(ROOT)  # the spec's config is found next to the spec, not in the cwd
    spec = sweep_spec.make_spec(d / "s.yaml")
    assert spec.base["env"] == "hopper" and spec.base["total_steps"] == 4096


def test_pyproject_ships_every_subpackage_and_the_configs():
    import tomllib

    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    # every folder of oc_jax/ with an __init__.py (setuptools' find_packages, without setuptools:
    # a fresh Python 3.12 venv has none)
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "oc_jax").rglob("__init__.py")}
    assert found and found <= set(tool["packages"]), found - set(tool["packages"])
    assert tool["package-dir"]["oc_jax.configs"] == "configs"
    assert tool["package-data"]["oc_jax.configs"] == ["*.yaml"]


@pytest.mark.slow
def test_wheel_carries_the_configs_and_finds_them_from_an_empty_directory(tmp_path):
    import os
    import subprocess
    import sys
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w",
                    str(tmp_path / "w")], check=True)
    (whl,) = (tmp_path / "w").glob("*.whl")
    names = zipfile.ZipFile(whl).namelist()
    shipped = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "configs").rglob("*.yaml"))
    assert sorted(n[len("oc_jax/"):] for n in names if n.endswith(".yaml")) == shipped
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target",
                    str(tmp_path / "site"), str(whl)], check=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    out = subprocess.run([sys.executable, "-m", "oc_jax", "config", "--config", "ppo_hopper"], cwd=empty,
                         env=env, capture_output=True, text=True, check=True).stdout
    assert "*Hopper-v5" in out and list(empty.iterdir()) == []
