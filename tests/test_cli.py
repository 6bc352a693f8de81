"""The command line under bad input: exit 2, one line on stderr, nothing created or changed.

Each row of `BAD` runs `oc_jax.cli.main` in-process (no compile may happen before the error, so a
row costs milliseconds); a few rows also run as real subprocesses (imports included, ~4 s each), and
the noise checks run a host PyFlyt env and (slow) a whole small training run in a subprocess.
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_jax.cli import main
from oc_jax.core.config import Config, to_dict
from oc_jax.quiet import NOISE

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(env="probe_counter", num_envs=4, horizon=64, num_minibatches=4, total_steps=128,
            iters_per_chunk=1, episode_length=10, hidden_sizes=(8,), num_seeds=2)


def _run_folder(d: Path, config: Config, checkpoint: bool = True, eval_episodes: int = 2) -> Path:
    """A run folder as `oc-jax train` and `oc-jax eval` leave it, with a tiny stand-in checkpoint."""
    from oc_jax.run import checkpoint as ckpt

    d.mkdir(parents=True)
    (d / "config.yaml").write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
    (d / "metrics.jsonl").write_text("".join(
        json.dumps({"seed": s, "env_steps": 64 * (t + 1), "episode_return": float(t)}) + "\n"
        for s in range(config.num_seeds) for t in range(2)))
    if checkpoint:
        ckpt.save(d, 2, {"a": np.arange(3.0), "b": np.zeros((2, 2), np.int32)},
                  {"chunk": 2, "env_steps": 128, "metric_rows": 4, "config": to_dict(config)})
    e = d / "eval"
    e.mkdir()
    (e / "trace.csv").write_text("episode,step,option,beta,option_terminated,reward,done\n"
                                 "0,0,0,0.5,0,1,0\n")
    (e / "eval.json").write_text(json.dumps({"episodes": eval_episodes, "returns": [1.0] * 2}))
    return d


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """tmp root with: run (probe env, checkpoint, eval of 2 episodes), pend (inverted_pendulum run
    for render), nockpt (no checkpoint), corrupt (garbage checkpoint arrays), sweep, a file, a
    read-only folder."""
    root = tmp_path_factory.mktemp("cli")
    _run_folder(root / "run", Config(**TINY))
    _run_folder(root / "pend", Config(env="inverted_pendulum", **{k: v for k, v in TINY.items()
                                                                  if k != "env"}))
    _run_folder(root / "nockpt", Config(**TINY), checkpoint=False)
    _run_folder(root / "corrupt", Config(**TINY))
    for f in (root / "corrupt" / "checkpoints").rglob("*"):
        if f.is_file() and {"a", "b"} & set(f.parts) and f.stat().st_size > 0:  # its two items
            f.write_bytes(b"garbage")
    from oc_jax.run import sweep_folder, sweep_spec

    (root / "sw").mkdir()
    sweep_folder.write_spec(sweep_spec.make_spec(overrides=dict(TINY), options=[1, 2]), root / "sw")
    (root / "afile").write_text("not a folder\n")
    (root / "ro").mkdir()
    (root / "ro" / "keep.txt").write_text("x")
    os.chmod(root / "ro", 0o555)
    (root / "spec_bad.yaml").write_text("grid: {lr: [1e-4]}\nwhat: 1\n")
    yield root
    os.chmod(root / "ro", 0o755)


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """{relative path: (mtime_ns, size)} of every file and folder under root."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            st = p.lstat()
            out[str(p.relative_to(root))] = (st.st_mtime_ns, st.st_size)
    return out


# (argv, text the one line must contain); paths are relative to the tmp root (the working dir)
BAD = [
    # train, device and host path
    (["train", "--set", "env=gym:NoSuchEnv-v0"], "gymnasium cannot make 'NoSuchEnv-v0'"),
    (["train", "--set", "env=gym:Pendulum-v9"], "gymnasium cannot make 'Pendulum-v9'"),
    pytest.param(["train", "--set", "env=pyflyt:Nope-v0"], "unknown PyFlyt id; known: pyflyt:",
                 marks=pytest.mark.skipif(importlib.util.find_spec("PyFlyt") is None,
                                          reason="PyFlyt is not installed (it cannot be on Python >= 3.12)")),
    (["train", "--set", "env=gym:CartPole-v1"], "only Box observation and Box action spaces"),
    (["train", "--set", "env=gym:Blackjack-v1"], "only Box observation and Box action spaces"),
    (["train", "--set", "env=nope"], "config field 'env'"),
    (["train", "--set", "total_steps=1e15"], "'total_steps': must be an integer in [1, 2147483647]"),
    (["train", "--set", "num_envs=3000000000", "horizon=3000000000"], "'num_envs'"),
    (["train", "--seeds", "2", "--set", "seed=2147483647"], "'seed'"),
    (["train", "--set", "hidden_sizes=[0]"], "'hidden_sizes'"),
    (["train", "--set", "lr=-1"], "config field 'lr'"),
    (["train", "--set", "horizon=100"], "'horizon': must be a multiple of num_envs=8"),
    (["train", "--set", "foo=1"], "unknown config key 'foo'"),
    (["train", "--set", "lr"], "override 'lr': must be KEY=VALUE"),
    (["train", "--config", "missing.yaml"], "config file 'missing.yaml': not found"),
    (["train", "--seeds", "abc"], "--seeds: invalid int value"),
    (["train", "--bogus"], "unrecognized arguments: --bogus"),
    (["train", "--set", "devices=4096"], "config field 'devices'"),
    (["train", "--set", "env=gym:Pendulum-v1", "--seeds", "2"], "'num_seeds': must be 1 for host env"),
    (["train", "--set", "env=gym:Pendulum-v1", "reset_pool=true"], "'reset_pool': must be false"),
    (["train", "--set", *(f"{k}={v}" for k, v in TINY.items() if k != "hidden_sizes"), "--out", "run"],
     "run folder 'run' already exists and is not empty"),
    (["train", "--out", "afile/x"], "afile' is a file, not a folder"),
    (["train", "--out", "afile"], "is a file, not a folder"),
    (["train", "--out", "ro/new"], "is not writable"),
    (["train", "--resume", "nowhere"], "is not a run folder (no config.yaml)"),
    (["train", "--resume", "run", "--set", "lr=1e-3"], "--resume takes the run folder's own config"),
    (["train", "--resume", "nockpt"], "has no checkpoint to resume from"),
    (["train", "--resume", "corrupt"], "cannot be read (partial or corrupt)"),
    # sweep
    (["sweep", "missing.yaml"], "sweep spec 'missing.yaml': not found"),
    (["sweep", "spec_bad.yaml"], "sweep spec key 'what'"),
    (["sweep", "--grid", "lr"], "grid 'lr': must be KEY=V1,V2"),
    (["sweep", "--grid", "nope=1,2"], "grid key 'nope': not a config key"),
    (["sweep", "--grid", "lr=1e-3,1e-3"], "distinct values"),
    (["sweep", "--options", "1", "2", "--only", "num_options=3"], "matches no cell"),
    (["sweep", "--only", "num_options"], "--only 'num_options': must be KEY=VALUE"),
    (["sweep", "--options", "1", "--only", "lr=1"], "--only key 'lr': not a grid key"),
    (["sweep", "--seeds", "0"], "sweep field 'seeds': must be a count in [1, "),
    (["sweep", "--compile-workers", "-1"], "--compile-workers: must be an integer in [0, 64]"),
    (["sweep", "--set", "env=gym:CartPole-v1"], "only Box observation"),
    (["sweep", "--out", "afile"], "is a file, not a folder"),
    (["sweep", "--out", "sw"], "sweep folder 'sw' already exists"),
    (["sweep", "--resume", "run"], "is not a sweep folder"),
    (["sweep", "--resume", "sw", "--only", "num_options=7"], "matches no cell"),
    # plot
    (["plot", "afile"], "neither a run folder"),
    (["plot", "run", "--bin", "0"], "--bin: must be an integer in [1,"),
    (["plot", "run", "--out", "curves.txt"], "must end in .png or .pdf or .svg"),
    (["plot", "run", "--out", "ro/c.png"], "is not writable"),
    # eval
    (["eval", "nowhere"], "is not a run folder (no config.yaml)"),
    (["eval", "run", "--episodes", "0"], "--episodes: must be an integer in [1, 10000]"),
    (["eval", "run", "--seed", "-3", "--out", "e2"], "--seed: must be an integer in [0,"),
    (["eval", "run", "--agent", "99", "--out", "e2"], "--agent 99: must be one of the run's seeds 0..1"),
    (["eval", "nockpt", "--out", "e2"], "has no checkpoint"),
    (["eval", "corrupt", "--out", "e2"], "cannot be read (partial or corrupt)"),
    (["eval", "run"], "evaluation folder 'run/eval' already exists"),
    (["eval", "run", "--out", "afile/e"], "is a file, not a folder"),
    # plot-options
    (["plot-options", "run", "--episode", "5"], "--episode 5: must be in 0..1"),
    (["plot-options", "run", "--episode", "-1"], "--episode: must be an integer in [0,"),
    (["plot-options", "run", "--eval", "nowhere"], "holds no evaluation (no trace.csv)"),
    (["plot-options", "afile"], "is not a run folder"),
    # render
    (["render", "pend", "--out", "x.avi"], "must end in .gif or .mp4"),
    (["render", "pend", "--size", "0", "0"], "--size W: must be an integer in [1, 8192]"),
    (["render", "pend", "--size", "480"], "--size: expected 2 arguments"),
    (["render", "pend", "--fps", "-1"], "--fps: must be a number in [0.01, 1000]"),
    (["render", "pend", "--fps", "1e-300"], "--fps: must be a number in [0.01, 1000]"),
    (["render", "pend", "--out", "missing/v.gif"], "folder 'missing' does not exist"),
    (["render", "pend", "--max-frames", "0"], "--max-frames: must be an integer in [1,"),
    (["render", "pend", "--episode", "7"], "--episode 7: must be in 0..1"),
    (["render", "pend", "--out", "ro/v.gif"], "is not writable"),
    (["render", "run", "--out", "x.gif"], "must end in .png or .pdf"),  # drawn as its timeline
]


@pytest.mark.parametrize("argv, match", BAD,
                         ids=[" ".join(getattr(p, "values", p)[0]) for p in BAD])
def test_bad_input_is_exit_2_one_line_nothing_written(argv, match, world, capsys, monkeypatch):
    if "ro/" in " ".join(argv) and os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    monkeypatch.chdir(world)
    before = snapshot(world)
    code = main(argv)  # argparse's errors too: the boundary returns their status
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("oc-jax: error:") and match in lines[0], lines[0]
    assert snapshot(world) == before, "a file was created or changed"
    assert not any(p.search(ln) for p in NOISE[:3] for ln in (out + err).splitlines())


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(var=st.sampled_from(["OC_JAX_NATIVE_THREADS", "OC_JAX_NATIVE_THREADS_FROM"]),
       raw=st.one_of(st.integers(-10**12, 0).map(str), st.integers(2**31, 10**13).map(str),
                     st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
                             min_size=1, max_size=8)
                     .filter(lambda t: t.strip() and not t.strip().lstrip("+").isdigit())))
def test_bad_thread_settings_of_the_c_engine_are_exit_2_naming_the_variable(var, raw, world,
                                                                          capsys, monkeypatch):
    """The C engine's environment variables are input too: anything but a whole number in
    [1, 2^31 - 1] stops `train` before any folder is made, with one line naming the variable."""
    monkeypatch.chdir(world)
    for name in ("OC_JAX_NATIVE_THREADS", "OC_JAX_NATIVE_THREADS_FROM"):  # one bad variable at a time
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv(var, raw)
    before = snapshot(world)
    code = main(["train", "--out", "new_run", "--set", "env=InvertedPendulum-v5", "physics=native"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and var in lines[0] and "Traceback" not in err, err
    assert snapshot(world) == before


def test_the_table_covers_every_subcommand():
    assert len(BAD) >= 30
    assert {getattr(p, "values", p)[0][0] for p in BAD} == {"train", "sweep", "plot", "eval",
                                                            "plot-options", "render"}


@pytest.mark.parametrize("argv, match", [
    (["train", "--set", "env=gym:CartPole-v1", "--out", "r"], "only Box observation"),
    pytest.param(["train", "--set", "env=gym:NoSuchEnv-v0"], "gymnasium cannot make",
                 marks=pytest.mark.slow),
    pytest.param(["train", "--set", "total_steps=1e15", "--out", "r"], "'total_steps'",
                 marks=pytest.mark.slow),
])
def test_bad_input_in_a_subprocess(argv, match, tmp_path):
    """The real command: exit 2, exactly one stderr line, empty stdout (no import noise), no folder."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "oc_jax", *argv], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stdout == "" and len(r.stderr.splitlines()) == 1 and match in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_mjx_import_prints_no_warp_lines():
    code = "from oc_jax.quiet import configure_runtime as c; c(); import mujoco.mjx"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    assert "warp" not in r.stdout + r.stderr


def test_the_first_import_of_any_module_prints_nothing():
    """The Python API: whichever module of the package a program imports first (here the one that
    first pulls in mujoco, through brax's running statistics, and evaluation's loader), and MJX
    after it, print nothing: the package's own import installs the filter (oc_jax/__init__.py)."""
    code = ("import importlib, sys; importlib.import_module(sys.argv[1]); import mujoco.mjx; "
            "print('done', file=sys.stderr)")
    for first in ("oc_jax.core.normalize", "oc_jax.report.evaluate"):
        r = subprocess.run([sys.executable, "-c", code, first], capture_output=True, text=True,
                           timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert r.returncode == 0, r.stderr
        assert (r.stdout, r.stderr) == ("", "done\n"), (first, r.stdout, r.stderr)


def test_pyflyt_host_env_prints_nothing(capfd):
    pytest.importorskip("PyFlyt")
    from oc_jax.envs.host_pool import HostVecEnv

    env = HostVecEnv("pyflyt:QuadX-Hover-v4", 1)
    for seed in (0, 1):  # every reset reconnects pybullet (its "argv[0]=" line)
        env.reset(seed)
        env.step(np.zeros((1, env.action_size), np.float32))
    env.close()
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)


def test_quiet_passes_real_output_and_drops_noise(capfd):
    from oc_jax.quiet import silenced

    with silenced():
        os.write(1, b"argv[0]=\n")
        os.write(2, b"pybullet build time: Jan 1 2025\nreal problem\n")
        print("Failed to import warp: No module named 'warp'")
    _, err = capfd.readouterr()
    assert err == "real problem\n"


@pytest.mark.slow
def test_small_training_run_prints_no_third_party_noise(tmp_path):
    """A whole `oc-jax train` (probe env, 2 updates): stdout is the 4 summary lines, stderr holds only
    the progress bar, and the horizon rounding notice, written to config.yaml."""
    argv = ["train", "--no-progress", "--out", "r", "--set",
            *(f"{k}={v}" for k, v in TINY.items() if k != "hidden_sizes"), "hidden_sizes=[8]",
            "total_steps=150"]
    r = subprocess.run([sys.executable, "-m", "oc_jax", *argv], cwd=tmp_path, capture_output=True,
                       text=True, timeout=900, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == "run folder: r" and len(r.stdout.splitlines()) == 4, r.stdout
    assert r.stderr.splitlines() == ["oc-jax: note: total_steps=150 is not a multiple of horizon=64: "
                                     "rounded down to 128 (2 updates), the value written to config.yaml"]
    assert yaml.safe_load((tmp_path / "r/config.yaml").read_text())["total_steps"] == 128


def _string_arguments() -> list[tuple[str, str, int]]:
    """(subcommand, the argument's option string or '' for a positional, how many positionals the
    subcommand requires) for every argument of `oc-jax` that takes a string, read from the parser."""
    import argparse

    from oc_jax.cli import parser

    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for cmd, p in sub.choices.items():
        need = sum(1 for a in p._actions if not a.option_strings and a.nargs not in ("?", "*"))
        for a in p._actions:
            if a.type is None and a.nargs != 0 and not isinstance(a, argparse._HelpAction):
                out.append((cmd, a.option_strings[-1] if a.option_strings else "", need))
    return out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arg=st.sampled_from(_string_arguments()))
def test_an_empty_value_for_any_string_argument_exits_2_naming_it_before_any_folder(arg, tmp_path,
                                                                                    capsys, monkeypatch):
    """`--out ''` once read as "not given" and wrote the default output; every string argument of
    every subcommand now refuses an empty value by name, before anything is written."""
    cmd, opt, need = arg
    monkeypatch.chdir(tmp_path)
    before = sorted(tmp_path.rglob("*"))
    argv = [cmd, ""] if not opt else [cmd, *["x"] * need, opt, ""]
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and "empty value" in err[0], (argv, err)
    assert f"argument {opt}" in err[0] if opt else "argument " in err[0]
    assert sorted(tmp_path.rglob("*")) == before
