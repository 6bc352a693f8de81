"""Every `oc-jax` command shown in README.md and docs/guide.md runs, in the order shown, at tiny size.

The commands are read from the docs' code blocks (so a command added there is run here) and run
in-process (`oc_jax.cli.main`) in a fresh folder, one folder per doc, with `[optional]` parts
dropped and `--set` sizes appended to `train` and `sweep` (a few updates of a tiny network).
Each must exit 0 with no traceback. Placeholders the docs use are provided: `runs/other` (a copy
of the doc's first run folder) and `my_spec.yaml` (a spec whose `config:` is a file beside it).

Default suite: device envs (MJX, the QuadX twin) are swapped for the `probe_counter` env, because
compiling an MJX env takes minutes on a 2-core CPU (a tiny ppo_hopper run: 216 s compile), and the
`render` commands (which need an MJX model and OpenGL) are left out. The slow test
(`pytest -m slow`) runs every command with its real env, render included. Lines that only set up a
venv, and `python -m experiments...` scripts (hours long; their own tests run them small), are not
commands of the program and are not run.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import shutil
import time
from pathlib import Path

import pytest

from oc_jax.cli import main
from oc_jax.core import config as cfg
from oc_jax.envs.registry import is_host_env

# both docs on one xdist worker: the guide's commands that compile what the README's did take
# those programs from the worker's compilation cache (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("docs_commands")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/guide.md")
TINY = ["total_steps=128", "horizon=64", "num_envs=4", "num_minibatches=2", "update_epochs=1",
        "hidden_sizes=[8]", "episode_length=16", "iters_per_chunk=1"]


def doc_commands(doc: str) -> list[str]:
    """The oc-jax command lines of `doc`'s code blocks, comments and `[optional]` parts dropped."""
    out, block = [], False
    for line in (ROOT / doc).read_text().splitlines():
        if line.startswith("```"):
            block = not block
            continue
        if not block:
            continue
        line = line.split(" # ")[0].strip()
        if "&&" in line:  # setup one-liners: the part after the venv set-up
            line = line.split("&&")[-1].strip()
        line = re.sub(r"\s*\[[^\]]*\]", "", line)
        if line.startswith(("oc-jax ", "python -m oc_jax ")) or line == "oc-jax":
            out.append(line)
    return out


def _argv(line: str) -> list[str]:
    words = shlex.split(line)
    return words[3:] if words[:3] == ["python", "-m", "oc_jax"] else words[1:]


def _sized(argv: list[str], real_envs: bool) -> list[str]:
    """`train` / `sweep` at tiny size (and, unless `real_envs`, device envs -> probe_counter)."""
    if argv[0] not in ("train", "sweep") or "--resume" in argv:
        return argv
    sets = list(TINY)
    if not real_envs:
        name = argv[argv.index("--config") + 1] if "--config" in argv else None
        env = cfg.load(name).env if argv[0] == "train" or name else None
        if env is None and argv[0] == "sweep":  # a spec: its base config's env
            from oc_jax.run.sweep_spec import make_spec

            spec = argv[1] if len(argv) > 1 and not argv[1].startswith("-") else None
            env = make_spec(spec).base["env"] if spec else cfg.Config.env
        if not is_host_env(env):  # the probe env has one engine: a doc's `physics=` goes too
            sets += ["env=probe_counter", "physics=auto"]
    return [*argv, "--no-progress", "--set", *sets]


def _placeholders(argv: list[str], here: Path) -> None:
    if "runs/other" in argv and not (here / "runs/other").exists():
        first = next(a for a in argv if a.startswith("runs/") and a != "runs/other")
        shutil.copytree(here / first, here / "runs/other")
    if "my_spec.yaml" in argv:
        (here / "mine").mkdir(exist_ok=True)
        (here / "mine" / "base.yaml").write_text("env: inverted_pendulum\nnum_options: 2\n")
        (here / "my_spec.yaml").write_text("config: mine/base.yaml\noptions: [1, 2]\nseeds: 2\n")


def missing_optional(rc: int, err: str) -> str | None:
    """The optional package a command refused to run without (exit 2, one line naming it), if that
    package is indeed not importable here; else None."""
    m = re.search(r"needs the optional dependency (\w+)", err)
    if rc == 2 and m and len(err.strip().splitlines()) == 1 and importlib.util.find_spec(m.group(1)) is None:
        return m.group(1)
    return None


def _run_doc(doc: str, here: Path, real_envs: bool, capsys, refused: list | None = None) -> list[str]:
    """Runs `doc`'s commands in order; returns those that ran. A command whose env needs an optional
    package that is not installed here (PyFlyt on Python 3.12) must refuse with exit 2 and one line
    naming it; it goes to `refused` instead (and fails the run when `refused` is None)."""
    ran = []
    for line in doc_commands(doc):
        argv = _argv(line)
        if argv and argv[0] == "render" and not real_envs:
            continue
        _placeholders(argv, here)
        t0 = time.time()
        rc = main(_sized(argv, real_envs))
        out, err = capsys.readouterr()
        if refused is not None and missing_optional(rc, err):
            refused.append(line)
            continue
        assert rc == 0 and "Traceback" not in err, f"{doc}: `{line}` -> exit {rc}\n{err[-2000:]}"
        ran.append(line)
        time.sleep(max(0.0, 1.05 - (time.time() - t0)))  # default run folders are named by the second
    return ran


def test_docs_show_the_commands_this_test_runs():
    for doc in DOCS:
        cmds = doc_commands(doc)
        assert len(cmds) >= 10 and any(c.startswith("oc-jax sweep") for c in cmds), (doc, cmds)
        for c in cmds:
            assert _argv(c)[0] in ("train", "sweep", "eval", "plot", "plot-options", "render", "envs",
                                   "config"), c


@pytest.mark.parametrize("doc", DOCS)
def test_every_doc_command_runs_at_tiny_size(doc, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    refused: list[str] = []
    ran = _run_doc(doc, tmp_path, real_envs=False, capsys=capsys, refused=refused)
    left_out = [c for c in doc_commands(doc) if c not in ran and c not in refused]
    assert all(_argv(c)[0] == "render" for c in left_out), left_out


@pytest.mark.slow
@pytest.mark.parametrize("doc", DOCS)
def test_every_doc_command_runs_with_its_real_env(doc, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert _run_doc(doc, tmp_path, real_envs=True, capsys=capsys) == doc_commands(doc)


def test_a_refusal_counts_as_missing_optional_only_when_the_package_is_absent():
    line = "oc-jax: error: env 'pyflyt:X' needs the optional dependency {} (No module named '{}'): pip ...\n"
    assert missing_optional(2, line.format("NoSuchPkgOcJax", "NoSuchPkgOcJax")) == "NoSuchPkgOcJax"
    assert missing_optional(2, line.format("numpy", "numpy")) is None  # installed: a real failure
    assert missing_optional(1, line.format("NoSuchPkgOcJax", "NoSuchPkgOcJax")) is None
    assert missing_optional(2, line.format("NoSuchPkgOcJax", "x") + "Traceback ...\n") is None
