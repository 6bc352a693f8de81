"""The shell's contract, by mechanism (oc_jax/run/folders.py, oc_jax/run/signals.py):

- ownership: a folder or file oc-jax did not write is never replaced, `--overwrite` or not;
- one writer per folder: a second writer is one line naming the first one's pid;
- atomic outputs: a replace cut by a signal (or kill -9) leaves the old output or the new one;
- signals from the first instruction: SIGINT/SIGTERM at several moments of a command's first
  seconds give 130/143, no traceback, and no folder or a resumable one;
- consistency: `--resume` refuses a metrics.jsonl that lost rows;
- validation: a property-based test generates command lines and config/spec files over the CLI's
  grammar (wrong types, extreme numbers, odd paths, existing foreign files) and asserts exit 0, or
  exit 2 with one line and the folder unchanged. It runs `config` (exit 0 or 2) and `train` /
  `sweep` / `plot` / `eval` whose input is bad in at least one generated way (exit 2 before any
  compile), so each example costs milliseconds.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_jax.cli import main
from oc_jax.core.config import Config, to_dict
from oc_jax.run import checkpoint, folders

ROOT = Path(__file__).resolve().parents[1]
TINY = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "total_steps=128",
        "iters_per_chunk=1", "episode_length=10", "hidden_sizes=[8]", "update_epochs=1"]


def snapshot(root: Path) -> dict[str, tuple[int, int, int]]:
    """{relative path: (mtime_ns, size, mode)} of everything under root."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            st_ = p.lstat()
            out[str(p.relative_to(root))] = (st_.st_mtime_ns, st_.st_size, st_.st_mode)
    return out


def one_line_exit_2(argv: list[str], capsys, match: str = "") -> str:
    code = main(argv)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("oc-jax: error:") and "Traceback" not in err, err
    assert match in lines[0], lines[0]
    return lines[0]


def stand_in_run(d: Path, marked: bool = True, rows: int = 4) -> Path:
    """A run folder as `oc-jax train` leaves it, with a tiny stand-in checkpoint after 4 rows."""
    c = Config(**{k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in TINY)}, num_seeds=2)
    d.mkdir(parents=True)
    write = folders.write_text if marked else (lambda p, text: p.write_text(text))
    if marked:
        folders.write_marker(d, "run")
    write(d / "config.yaml", yaml.safe_dump(to_dict(c), sort_keys=False))
    write(d / "metrics.jsonl", "".join(
        json.dumps({"seed": s, "env_steps": 64 * (t + 1), "episode_return": float(t)}) + "\n"
        for t in range(2) for s in range(2))[: None if rows >= 4 else 0])
    checkpoint.save(d, 2, {"a": np.arange(3.0)},
                    {"chunk": 2, "env_steps": 128, "metric_rows": 4, "config": to_dict(c)})
    return d


# --- ownership ------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["train", "sweep"])
def test_a_look_alike_folder_and_its_user_files_survive_overwrite(command, tmp_path, capsys):
    """A folder that looks like a run or sweep folder by its file names, but carries no marker."""
    look = tmp_path / "mine"
    look.mkdir()
    for name, text in (("config.yaml", "env: x\n"), ("metrics.jsonl", "{}\n"), ("sweep.yaml", "a: 1\n"),
                       ("thesis.tex", "my thesis\n")):
        (look / name).write_text(text)
    before = snapshot(tmp_path)
    one_line_exit_2([command, "--out", str(look), "--overwrite", "--no-progress", "--set", *TINY],
                    capsys, "no .oc-jax marker")
    assert snapshot(tmp_path) == before


def test_eval_overwrite_refuses_an_unmarked_evaluation_and_plot_a_user_file(tmp_path, capsys):
    run = stand_in_run(tmp_path / "run")
    ev = run / "eval"
    ev.mkdir()
    (ev / "eval.json").write_text("{}")
    (ev / "notes.txt").write_text("mine")
    mine = tmp_path / "mine.svg"
    mine.write_text("<svg/>")
    before = snapshot(tmp_path)
    one_line_exit_2(["eval", str(run), "--overwrite"], capsys, "no .oc-jax marker")
    one_line_exit_2(["plot", str(run), "--out", str(mine)], capsys, "already exists")
    one_line_exit_2(["plot", str(run), "--out", str(mine), "--overwrite"], capsys, "not written by oc-jax")
    assert snapshot(tmp_path) == before


def test_plot_replaces_its_own_figure_only_with_overwrite(tmp_path, capsys):
    run = stand_in_run(tmp_path / "run")
    out = tmp_path / "fig.svg"
    assert main(["plot", str(run), "--out", str(out)]) == 0
    assert folders.owns_file(out) and folders.OUTPUT_TAG in out.read_text()
    one_line_exit_2(["plot", str(run), "--out", str(out)], capsys, "already exists")
    assert main(["plot", str(run), "--out", str(out), "--overwrite", "--title", "again"]) == 0
    assert "again" in out.read_text()
    # no temporaries; the manifest of the folder records the figure
    assert sorted(p.name for p in tmp_path.iterdir()) == [folders.MANIFEST, "fig.svg", "run"]


def test_folders_from_before_the_marker_still_resume_eval_and_plot(tmp_path, capsys):
    old = stand_in_run(tmp_path / "old", marked=False)
    assert folders.folder_kind(old) is None and folders.legacy_kind(old) == "run"
    assert main(["plot", str(old), "--out", str(tmp_path / "c.png")]) == 0
    folders.lock_existing(old).release()  # --resume takes the writer's lock of an unmarked run


# --- one writer -----------------------------------------------------------------------------------
HOLD = textwrap.dedent("""
    import sys, time
    from oc_jax.run.folders import claim_folder
    c = claim_folder(sys.argv[1])
    print("held", flush=True)
    time.sleep(60)
""")


def test_a_second_writer_is_one_line_naming_the_first_ones_pid(tmp_path, capsys):
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "held"
        before = snapshot(tmp_path)
        for argv in (["train", "--out", str(out), "--no-progress", "--set", *TINY],
                     ["train", "--out", str(out), "--overwrite", "--no-progress", "--set", *TINY],
                     ["sweep", "--out", str(out), "--overwrite", "--no-progress", "--set", *TINY]):
            one_line_exit_2(argv, capsys, f"is being written by process {holder.pid}")
        with pytest.raises(folders.RunDirError, match=f"process {holder.pid}"):
            folders.lock_existing(out)  # what --resume takes
        assert snapshot(tmp_path) == before
    finally:
        holder.kill()
        holder.wait()
    folders.lock_existing(out).release()  # the holder's exit freed the lock


@pytest.mark.slow
def test_two_trains_started_together_one_wins_and_no_row_is_doubled(tmp_path):
    out = tmp_path / "same"
    cmd = [sys.executable, "-m", "oc_jax", "train", "--out", str(out), "--no-progress", "--set", *TINY]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    ps = [subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
          for _ in range(2)]
    res = [(p.wait(timeout=600), p.stderr.read()) for p in ps]
    assert sorted(rc for rc, _ in res) == [0, 2], res
    err = next(e for rc, e in res if rc == 2)
    assert len(err.strip().splitlines()) == 1 and ("being written by process" in err
                                                   or "already exists" in err), err
    rows = (out / "metrics.jsonl").read_text().splitlines()
    assert len(rows) == len({(json.loads(r)["seed"], json.loads(r)["env_steps"]) for r in rows}) == 4


# --- atomic outputs -------------------------------------------------------------------------------
STAGED = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from oc_jax.run import folders, signals
    signals.install_exit_handlers()
    out, how = Path(sys.argv[1]), sys.argv[2]
    with folders.staged_folder(out, "eval", overwrite=True) as tmp:
        folders.write_text(tmp / "eval.json", '{"new": 1}')
        (tmp / ".trace.csv.tmp-1-0123abcd.csv").write_text("half")  # an atomic write, cut
        os.kill(os.getpid(), signal.SIGKILL if how == "kill" else signal.SIGTERM)
        folders.write_text(tmp / "trace.csv", "whole")
""")


@pytest.mark.parametrize("how", ["term", "kill"])
def test_a_replace_cut_by_a_signal_leaves_the_old_evaluation(how, tmp_path):
    out = tmp_path / "eval"
    out.mkdir()
    folders.write_marker(out, "eval")
    folders.write_text(out / "eval.json", '{"old": 1}')
    r = subprocess.run([sys.executable, "-c", STAGED, str(out), how], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert r.returncode == (143 if how == "term" else -9), r.stderr
    assert "Traceback" not in r.stderr
    assert json.loads((out / "eval.json").read_text()) == {"old": 1}
    left = sorted(p.name for p in tmp_path.iterdir())
    if how == "term":
        assert left == ["eval"], left
    else:  # kill -9: no handler ran, a stale temporary is left ...
        assert left[1] == "eval" and left[0].startswith(".eval.staged-"), left
    with folders.staged_folder(out, "eval", overwrite=True) as tmp:  # ... the next writer removes
        folders.write_text(tmp / "eval.json", '{"new": 2}')
    assert json.loads((out / "eval.json").read_text()) == {"new": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval"]


# --- signals from the first instruction -----------------------------------------------------------
# `oc-jax ARGS`, once the interpreter has started: the console script's import of oc_jax.cli, then main
STARTED = "import sys; print('started', flush=True); from oc_jax.cli import main; sys.exit(main())"


@pytest.mark.parametrize("delay, sig", [(0.3, signal.SIGINT), (1.0, signal.SIGTERM),
                                        (2.5, signal.SIGINT), (5.0, signal.SIGTERM)])
def test_a_signal_in_the_first_seconds_exits_cleanly(delay, sig, tmp_path):
    """`delay` counts from the end of the interpreter's own start-up (the one moment before `main`
    that oc-jax cannot cover, docs/reliability.md), which on a loaded machine takes seconds."""
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-c", STARTED, "train", "--out", str(out), "--no-progress",
                          "--set", *TINY, "total_steps=64000"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.stdout.readline() == "started\n"
    time.sleep(delay)
    p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 128 + sig, (p.returncode, err)
    assert "Traceback" not in err and "Exception ignored" not in err and len(err.splitlines()) <= 2, err
    if out.exists():  # stopped while training: resumable (a checkpoint), else rolled back
        assert checkpoint.latest(out) is not None, sorted(os.listdir(out))


NO_CHILDREN = textwrap.dedent("""
    import os, subprocess, sys
    started = []
    popen_init = subprocess.Popen.__init__
    def record(self, args, *a, **kw):
        started.append(args)
        return popen_init(self, args, *a, **kw)
    subprocess.Popen.__init__ = record
    fork = os.fork
    os.fork = lambda: started.append("fork") or fork()
    from oc_jax.cli import main
    rc = main(sys.argv[1:])
    print("children:", started, flush=True)
    sys.exit(rc)
""")


@pytest.mark.parametrize("env", ["probe_counter", "InvertedPendulum-v5"])
def test_a_device_train_starts_no_child_process(env, tmp_path):
    """No process outlives a signal's exit to write into the terminal after oc-jax's one line.
    A library may start children on import (glfw's library probe, under `import mujoco` with
    MUJOCO_GL unset: their BrokenPipeError tracebacks once followed "oc-jax: stopped"), so this runs
    the whole command and checks that nothing at all was started."""
    env_vars = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    r = subprocess.run([sys.executable, "-c", NO_CHILDREN, "train", "--out", str(tmp_path / "r"),
                        "--no-progress", "--set", *TINY, f"env={env}"], capture_output=True,
                       text=True, env={**env_vars, "PYTHONPATH": str(ROOT)}, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "children: []" in r.stdout, r.stdout[-2000:]


# --- a full disk: tests/test_fuzz_full_disk.py (every command, a generated file size limit) -----

# --- host runs ------------------------------------------------------------------------------------
HOST_SET = ["env=gym:InvertedPendulum-v5", "host_vector=async", "num_envs=2", "horizon=32",
            "num_minibatches=2", "update_epochs=1", "hidden_sizes=[8]", "iters_per_chunk=1",
            "total_steps=384", "num_options=2"]


def _ctrl_c(out: Path, when) -> tuple[int, str]:
    """`oc-jax train` of a host env (async worker processes) in its own session; Ctrl-C (SIGINT to
    the whole process group, workers included) once `when()` holds."""
    p = subprocess.Popen([sys.executable, "-m", "oc_jax", "train", "--out", str(out), "--no-progress",
                          "--set", *HOST_SET], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True)
    deadline = time.time() + 300
    while not when() and time.time() < deadline and p.poll() is None:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=300)
    return p.returncode, err


@pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="needs gymnasium[mujoco]")
def test_ctrl_c_of_a_host_run_during_the_compile_and_the_training(tmp_path):
    """Host envs step inside the compiled rollout (an ordered callback into worker processes): a
    Ctrl-C while the program compiles rolls the folder back; one while it trains finishes the update,
    writes a checkpoint and exits 130, and the run resumes to its end with no row twice."""
    out = tmp_path / "compiling"
    rc, err = _ctrl_c(out, lambda: (out / "config.yaml").exists())
    assert rc == 130 and "Traceback" not in err and len(err.strip().splitlines()) <= 2, (rc, err)
    assert not out.exists() or checkpoint.latest(out) is not None
    out = tmp_path / "training"
    metrics = out / "metrics.jsonl"
    rc, err = _ctrl_c(out, lambda: metrics.exists() and metrics.stat().st_size > 0)
    assert rc == 130 and "Traceback" not in err and "Resume with" in err, (rc, err)
    assert len(err.strip().splitlines()) <= 2, err
    done = checkpoint.latest(out)
    assert done is not None and len(metrics.read_text().splitlines()) == done
    r = subprocess.run([sys.executable, "-m", "oc_jax", "train", "--resume", str(out), "--no-progress",
                        ], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)},
                       timeout=600, input=None)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [json.loads(x)["env_steps"] for x in metrics.read_text().splitlines()]
    assert rows == [32 * (i + 1) for i in range(12)]


# --- consistency ----------------------------------------------------------------------------------
def test_resume_refuses_a_metrics_file_that_lost_rows(tmp_path, capsys):
    run = stand_in_run(tmp_path / "run", rows=0)
    before = snapshot(tmp_path)
    one_line_exit_2(["train", "--resume", str(run), "--no-progress"], capsys, "4 rows are missing")
    assert snapshot(tmp_path) == before


def test_sweep_spec_fields_are_type_checked_and_config_is_relative_to_the_spec(tmp_path, capsys,
                                                                                 monkeypatch):
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "base.yaml").write_text("env: probe_counter\n")
    for bad, field in (("config: 5", "config"), ("set: [1, 2]", "set"), ("grid: [lr]", "grid"),
                       ("options: [a]", "options"), ("seeds: 1.5", "seeds")):
        (tmp_path / "specs" / "s.yaml").write_text(bad + "\n")
        one_line_exit_2(["sweep", str(tmp_path / "specs" / "s.yaml"), "--out", str(tmp_path / "o")],
                        capsys, f"sweep field '{field}'")
    from oc_jax.run.sweep_spec import make_spec

    (tmp_path / "specs" / "s.yaml").write_text("config: base.yaml\noptions: [1, 2]\n")
    monkeypatch.chdir(ROOT)  # another folder: config: is still found beside the spec
    assert make_spec(tmp_path / "specs" / "s.yaml").base["env"] == "probe_counter"


# --- validation over the CLI's grammar ------------------------------------------------------------
NUMBERS = st.one_of(st.integers(-2**40, 2**40), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([1e39, -1e39, 1e-46, 5e-324, 2**31, 2**31 - 1, -2**31 - 1, 0]))
KEYS = st.sampled_from(sorted(f for f in to_dict(Config())) + ["nope", "LR", ""])
VALUES = st.one_of(NUMBERS.map(repr), st.sampled_from(["[1,2]", "{a: 1}", "abc", "", "null", "true",
                                                       "'3e-4'", "1e400", "-0.0"]))
PATHS = st.sampled_from(["afile", "afile/sub", "mine", "mine/deep/er", "x" * 300, "ok/" + "y" * 256,
                         "newdir", "ro/new", "run", "with space", "ünï/kód", "-dash", "new\nline",
                         "ok/./../newdir", "", ".", "/proc", "/proc/x"])
SPEC_FIELDS = st.dictionaries(st.sampled_from(["config", "set", "options", "seeds", "grid", "what"]),
                              st.one_of(NUMBERS, st.text(max_size=5), st.lists(st.integers(-2, 3),
                                                                               max_size=3),
                                        st.dictionaries(KEYS, NUMBERS, max_size=2)), max_size=3)


@st.composite
def command_lines(draw):
    """(argv, spec or None): a command whose input is generated over the grammar."""
    cmd = draw(st.sampled_from(["config", "train", "sweep", "sweep-spec", "plot", "eval"]))
    sets = [f"{draw(KEYS)}={draw(VALUES)}" for _ in range(draw(st.integers(0, 3)))]
    if cmd == "config":
        return ["config", "--set", *TINY, *sets] if sets else ["config"], None
    out = draw(PATHS)
    if cmd == "plot":
        return ["plot", "run", "--out", out + draw(st.sampled_from([".png", ".svg", ".txt", ""])),
                *(["--overwrite"] if draw(st.booleans()) else []),
                "--bin", str(draw(st.integers(-3, 2**33)))], None
    if cmd == "eval":
        return ["eval", "run", "--out", out, "--episodes", str(draw(st.integers(-3, 10**6))),
                "--seed", str(draw(st.integers(-3, 2**33)))], None
    flags = ["--overwrite"] if draw(st.booleans()) else []
    # the generated --set values come last: each train/sweep has at least one bad input below
    bad = draw(st.sampled_from(["path", "value"]))
    if bad == "path":
        out = draw(st.sampled_from(["afile", "afile/sub", "mine", "x" * 300, "ok/" + "y" * 256,
                                    "new\nline", "/proc/x", "."]))
    else:
        sets.append(draw(st.sampled_from(  # each refused: past float32 / int32, or not a number
            ["lr=1e39", "lr=1e-46", "lr=-1e39", "lr=abc", "lr=[1]", "eta=1e-46", "eta=-1e39",
             "gamma=1e39", "gamma=abc", "seed=99999999999", "seed=abc", "num_envs=99999999999",
             "num_envs=[1]"])))
    head = ["train"] if cmd == "train" else ["sweep"]
    spec = draw(SPEC_FIELDS) if cmd == "sweep-spec" else None
    if spec is not None:
        head.append("spec.yaml")
    return [*head, "--out", out, *flags, "--no-progress", "--set", *TINY, *sets], spec


@pytest.fixture(scope="module")
def grammar_world(tmp_path_factory):
    root = tmp_path_factory.mktemp("grammar")
    stand_in_run(root / "run")
    (root / "afile").write_text("a file of mine\n")
    for name in ("afile.png", "afile.svg", "mine.png"):  # foreign files where a figure would go
        (root / name).write_text("a figure of mine\n")
    (root / "mine").mkdir()
    (root / "mine" / "config.yaml").write_text("env: probe_counter\n")
    (root / "mine" / "metrics.jsonl").write_text("{}\n")
    (root / "ok").mkdir()
    (root / "ro").mkdir()
    os.chmod(root / "ro", 0o555)
    yield root
    os.chmod(root / "ro", 0o755)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(case=command_lines())
def test_any_command_line_exits_0_or_2_with_one_line_and_the_tree_unchanged(case, grammar_world,
                                                                            capsys, monkeypatch):
    argv, spec = case
    if "ro/new" in argv and os.geteuid() == 0:
        return  # root writes into read-only folders
    monkeypatch.chdir(grammar_world)
    spec_file = grammar_world / "spec.yaml"
    if spec is not None:
        spec_file.write_text(yaml.safe_dump(spec))
    before = snapshot(grammar_world)
    try:
        code = main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    out, err = capsys.readouterr()
    spec_file.unlink(missing_ok=True)
    if code == 0:
        assert argv[0] in ("config", "plot"), (argv, err)
        if argv[0] == "plot":  # its one output (and the folders to it), nothing else
            new = set(snapshot(grammar_world)) - set(before)
            target = Path(os.path.normpath(argv[3]))
            assert new <= {str(target), *map(str, target.parents),  # and the manifest beside it
                           str(target.parent / folders.MANIFEST)}, new
            for n in sorted(new, key=len, reverse=True):  # the next example sees the same world
                q = grammar_world / n
                q.rmdir() if q.is_dir() else q.unlink()
        return
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, (argv, code, err)
    after = snapshot(grammar_world)
    before.pop("spec.yaml", None)
    assert after == before, (argv, err, set(after) ^ set(before))


def test_numbers_past_float32_and_int32_are_refused_by_name(capsys):
    for kv, field in (("lr=1e39", "lr"), ("lr=1e-46", "lr"), ("eta=-1e39", "eta"),
                      ("seed=99999999999", "seed"), ("hidden_sizes=[8,4294967296]", "hidden_sizes")):
        one_line_exit_2(["config", "--set", kv], capsys, f"config field '{field}'")
    assert math.isfinite(float(np.float32(3e38)))  # the bound is float32's own
