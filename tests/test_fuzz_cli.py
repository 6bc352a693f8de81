"""The CLI fuzzer: generated command lines of every command, config and sweep-spec documents, odd
strings and env ids, over a world of run folders and files of the user's, against the contract:

- the exit status is 0 or 2 (4 only for `render` without OpenGL; 130/143 when signalled);
- stderr has at most 2 lines (a notice and the error) and no traceback;
- on exit 2 nothing under the working folder was created, changed or deleted;
- an input that is bad by construction (`Case.bad` says why) is exit 2, never accepted.

The commands run in-process through `oc_jax.cli.main(argv)` (the error boundary included). Nothing
compiles: the first call that would compile or train (the loop, the sweep runner, the evaluator,
the renderer's child) is replaced by one that ends the command with exit 0 ("accepted"), so an
example costs milliseconds and every check before it runs for real. A few real subprocesses cover
what in-process calls cannot: the interpreter's start and end (a closed stdout pipe, a signal) and
what libraries print to the file descriptors or write into the working folder.

`test_fuzz_cli_bounded` runs in the default suite (a fixed example budget); `test_fuzz_cli_long`
runs the same property with many more examples: `python -m pytest -m fuzz tests/test_fuzz_cli.py`.
A full disk, the one state in-process calls cannot make (the file size limit of a process), is
tests/test_fuzz_full_disk.py: every command that writes, as a real process under a generated limit.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_jax.cli import main
from oc_jax.core.config import Config, to_dict

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(env="probe_counter", num_envs=4, horizon=64, num_minibatches=4, total_steps=128,
            iters_per_chunk=1, episode_length=10, hidden_sizes=[8], update_epochs=1)
TINY_SET = [f"{k}={json.dumps(v) if isinstance(v, list) else v}" for k, v in TINY.items()]
pytestmark = pytest.mark.xdist_group("fuzz_cli")


# --- the world -------------------------------------------------------------------------------------
def _run_folder(d: Path, config: Config, meta_config: Config | None = None, rows: int = 2) -> Path:
    """A marked run folder as `oc-jax train` and `eval` leave it, with a stand-in checkpoint whose
    meta names `meta_config` (default: `config`; another one: a checkpoint copied from another
    run)."""
    from oc_jax.report.plots import duration_bin_labels
    from oc_jax.run import folders
    from oc_jax.run.drivers import save_device

    nbins = len(duration_bin_labels())
    d.mkdir(parents=True)
    folders.write_marker(d, "run")
    (d / "config.yaml").write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
    (d / "metrics.jsonl").write_text("".join(
        json.dumps({"seed": s, "env_steps": 64 * (t + 1), "episode_return": float(t)}) + "\n"
        for t in range(rows) for s in range(config.seed, config.seed + config.num_seeds)))
    save_device(d, 2, _zero_state(meta_config or config),
                {"env_steps": 128, "metric_rows": rows * config.num_seeds,
                 "config": to_dict(meta_config or config)})
    e = d / "eval"
    e.mkdir()
    folders.write_marker(e, "eval")
    (e / "trace.csv").write_text("episode,step,option,beta,option_terminated,reward,done\n"
                                 "0,0,0,0.5,0,1,0\n0,1,1,0.5,1,1,1\n")
    (e / "eval.json").write_text(json.dumps({
        "episodes": 1, "returns": [2.0], "option_stats": {
            "option_usage": [0.5, 0.5], "option_duration": 1.0,
            "option_duration_hist": [[1, 2] + [0] * (nbins - 2), [0, 1] + [0] * (nbins - 2)]}}))
    return d


def _zero_state(config: Config):
    """A training state of `config`'s shapes, all zeros: a checkpoint the evaluator restores, made
    without compiling anything (`jax.eval_shape` of the init)."""
    import jax

    from oc_jax.core.train import make_train, seed_keys

    init = jax.vmap(make_train(config).init, in_axes=(0, None))
    abstract = jax.eval_shape(init, seed_keys(config.seed, config.num_seeds), config.hparams())
    return jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), abstract)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """run (probe env, 2 seeds), copied (seed 1's config, seed 0's checkpoint), pend (renderable),
    '$x^$' (a run whose name is bad TeX), a sweep folder, the user's files and a read-only folder."""
    root = tmp_path_factory.mktemp("fuzz")
    base = Config(**{**TINY, "hidden_sizes": (8,)}, num_seeds=2)
    _run_folder(root / "run", base)
    _run_folder(root / "copied", Config(**{**TINY, "hidden_sizes": (8,)}, seed=1),
                meta_config=Config(**{**TINY, "hidden_sizes": (8,)}, seed=0))
    _run_folder(root / "pend", Config(**{**TINY, "hidden_sizes": (8,), "env": "inverted_pendulum"}))
    _run_folder(root / "$x^$", base)
    from oc_jax.run import sweep_folder, sweep_spec

    (root / "sw").mkdir()
    sweep_folder.write_spec(sweep_spec.make_spec(overrides={**TINY, "hidden_sizes": (8,)}, options=[1, 2]),
                            root / "sw")
    (root / "afile").write_text("a file of mine\n")
    (root / "mine").mkdir()  # looks like a run folder, is not one
    (root / "mine" / "config.yaml").write_text("env: probe_counter\n")
    (root / "mine" / "NOTES.txt").write_text("my notes\n")
    (root / "curves.png").write_text("a figure of mine\n")
    (root / "ro").mkdir()
    (root / "ro" / "keep.txt").write_text("x")
    os.chmod(root / "ro", 0o555)
    yield root
    os.chmod(root / "ro", 0o755)


def snapshot(root: Path) -> dict[str, tuple[int, int, int]]:
    """{relative path: (mtime_ns, size, mode)} of everything under root."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            s = p.lstat()
            out[os.path.relpath(p, root)] = (s.st_mtime_ns, s.st_size, s.st_mode)
    return out


class Accepted(SystemExit):
    """The command got past every check to the point where it would compile: exit 0."""

    def __init__(self):
        super().__init__(0)


@pytest.fixture(scope="module")
def no_compile():
    """Replace the first call that would compile or train with `Accepted`."""
    from oc_jax.report import evaluate, render
    from oc_jax.run import runner, sweep

    def accept(*a, **k):
        raise Accepted()

    mp = pytest.MonkeyPatch()
    for mod, name in ((runner, "train"), (sweep, "run_sweep"), (evaluate, "evaluate"),
                      (evaluate, "evaluate_host"), (render, "render_qpos")):
        mp.setattr(mod, name, accept)
    yield
    mp.undo()


# --- the grammar ----------------------------------------------------------------------------------
TEX_BAD = ["$\\foo$", "$x^$", "$\\frac{1}{$", "$$"]  # matplotlib's mathtext cannot parse
TEX_OK = ["$a$", "plain", "50%", "under_score", "$x^2$", "$$$", "a$b"]
ODD = ["tab\there", "bell\x07", "esc\x1b[31m", os.fsdecode(b"bad\xff\xfe"), "x" * 5000, " ", "ünï",
       "new\nline", "", "-"]
ENV_BAD = ["gym:Reacher-v2", "gym:Ant-v2", "gym:HalfCheetah-v3", "gym:Hopper-v3", "gym:NoSuch-v0",
           "gym:CartPole-v1", "gym:", "pyflyt:Nope-v0", "nope"]
INTS = st.one_of(st.integers(-3, 20), st.integers(-2**40, 2**40), st.sampled_from([2**31, 2**63]))
NUMS = st.one_of(INTS, st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from([1e-300, 1e-9, 1e39, -0.0]))
KEYS = sorted(to_dict(Config()))


@dataclass
class Case:
    argv: list[str]
    files: dict[str, bytes]  # written into the world before the call, removed after
    bad: str | None  # why the input is bad by construction (then exit 2 is required)
    env: dict[str, str | None] | None = None  # environment variables for the call (None: unset)


def _list_text(draw) -> tuple[str, bool]:
    """hidden_sizes text: -> (text, well formed)."""
    n = draw(st.integers(1, 3))
    items = [str(draw(st.integers(1, 64))) for _ in range(n)]
    sep = draw(st.sampled_from([",", ", ", ",,", ";"]))
    left = draw(st.sampled_from(["[", "", "]]", "[["]))
    right = draw(st.sampled_from(["]", "", "[[", "]]"]))
    text = left + sep.join(items) + right
    ok = (n == 1 or sep in (",", ", ")) and (left, right) in (("[", "]"), ("", ""))
    return text, ok


def _yaml_doc(draw, keys: list[str]) -> tuple[bytes, str | None]:
    """A YAML document over `keys`: -> (bytes, why bad or None when it may be fine)."""
    kind = draw(st.sampled_from(["plain", "duplicate", "deep", "scalar", "list", "huge", "binary"]))
    if kind == "duplicate":
        k = draw(st.sampled_from(keys))
        return f"{k}: 1\n{k}: 2\n".encode(), f"duplicate key {k}"
    if kind == "deep":
        n = draw(st.sampled_from([50, 3000, 20000]))
        return (f"{keys[0]}: " + "[" * n + "]" * n + "\n").encode(), "a list where a value goes"
    if kind == "scalar":
        return draw(st.sampled_from([b"3\n", b"- a\n- b\n", b"'text'\n"])), "not a mapping"
    if kind == "list":
        return f"{draw(st.sampled_from(keys))}: [1, [2, {{a: 3}}]]\n".encode(), None
    if kind == "huge":
        return ("x" * draw(st.sampled_from([10, 10**6])) + ": 1\n").encode(), "an unknown key"
    if kind == "binary":
        return draw(st.sampled_from([b"\xff\xfe\x00a: 1\n", b"a: \x07\n", b"{\n"])), "not YAML text"
    d = {draw(st.sampled_from(keys)): draw(NUMS) for _ in range(draw(st.integers(0, 3)))}
    return yaml.safe_dump(d).encode(), None


@st.composite
def cases(draw) -> Case:
    cmd = draw(st.sampled_from(["train", "train-config", "train-resume", "sweep", "sweep-spec",
                                "plot", "eval", "plot-options", "render", "config", "envs"]))
    if cmd == "envs":
        return Case(["envs"], {}, None)
    sets, why = [], {}  # key -> why its value is bad (None: it may be fine); a key set twice: the last wins
    for _ in range(draw(st.integers(0, 2))):
        what = draw(st.sampled_from(["list", "timeout", "env", "value", "odd"]))
        if what == "list":
            text, ok = _list_text(draw)
            sets.append(f"hidden_sizes={text}")
            why["hidden_sizes"] = None if ok else f"malformed list {text}"
        elif what == "timeout":
            v = draw(st.sampled_from([0, 1e-9, 1e-3, 5, 60, 1e9, -1]))
            sets.append(f"host_step_timeout={v}")
            why["host_step_timeout"] = None if v == 0 or 1 <= v <= 86400 else f"host_step_timeout={v}"
        elif what == "env":  # `config` prints the settings and builds no env
            e = draw(st.sampled_from(ENV_BAD))
            sets.append(f"env={e}")
            why["env"] = (f"env {e}" if cmd != "config" or not e.startswith(("gym:", "pyflyt:"))
                          else None)
        else:
            k = draw(st.sampled_from(KEYS))
            sets.append(f"{k}={draw(NUMS)!r}" if what == "value"
                        else f"{k}={draw(st.sampled_from(ODD + TEX_BAD))}")
            why[k] = None
    bad = next((w for w in why.values() if w), None)
    if cmd == "config":
        return Case(["config", "--set", *TINY_SET, *sets] if sets else ["config"], {}, bad)
    out = draw(st.sampled_from(["new", "ok/new", "afile", "mine", "run", "ro/new", *ODD[:4],
                                os.fsdecode(b"r\xff")]))
    if cmd in ("train", "train-config"):
        argv = ["train", "--no-progress", "--out", out, "--set", *TINY_SET, *sets]
        files = {}
        if cmd == "train-config":
            doc, why = _yaml_doc(draw, KEYS)
            files["c.yaml"] = doc
            argv[1:1] = ["--config", "c.yaml"]
            bad = bad or why
        if draw(st.booleans()):
            argv.append("--distributed")
            bad = bad or "--distributed without a coordinator"
        if draw(st.booleans()):
            argv.append("--overwrite")
        return Case(argv, files, bad, env={"JAX_COORDINATOR_ADDRESS": None, "SLURM_JOB_ID": None,
                                           "OMPI_COMM_WORLD_SIZE": None})
    if cmd == "train-resume":
        target = draw(st.sampled_from(["run", "copied", "mine", "afile", "nowhere"]))
        argv = ["train", "--no-progress", "--resume", target]
        if draw(st.booleans()):
            return Case([*argv, "--overwrite"], {}, "--resume with --overwrite")
        return Case(argv, {}, None if target == "run" else f"--resume {target}")
    if cmd in ("sweep", "sweep-spec"):
        argv = ["sweep", "--no-progress", "--out", out, "--set", *TINY_SET, *sets]
        files = {}
        grid = draw(st.sampled_from(["", "lr=1e-4,3e-4", "lr=1e-4,", "lr=,", "lr=1e-4", "eta=0,,1"]))
        if grid:
            argv += ["--grid", grid]
            if grid.endswith(",") or ",," in grid or grid == "lr=,":
                bad = bad or f"--grid {grid}"
        if cmd == "sweep-spec":
            kind = draw(st.sampled_from(["scalar-grid", "list-grid", "doc"]))
            if kind == "scalar-grid":
                files["s.yaml"] = b"grid: {lr: 1e-4}\n"
                bad = bad or "a scalar grid value"
            elif kind == "list-grid":
                files["s.yaml"] = b"grid: {lr: [1e-4, 3e-4]}\n"
            else:
                doc, why = _yaml_doc(draw, ["config", "set", "options", "seeds", "grid"])
                files["s.yaml"] = doc
                bad = bad or why
            argv.insert(1, "s.yaml")
        if draw(st.booleans()):
            argv.append("--overwrite")
        return Case(argv, files, bad)
    bad = None  # the commands below take no --set
    if cmd == "plot":
        dirs = draw(st.lists(st.sampled_from(["run", "$x^$", "sw", "copied"]), min_size=1, max_size=3))
        argv = ["plot", *dirs, "--out", draw(st.sampled_from(["new.png", "curves.png", "ok/c.svg",
                                                               "afile", "ro/c.png", "x.txt"]))]
        if draw(st.booleans()):
            title = draw(st.sampled_from(TEX_BAD + TEX_OK + ODD))
            argv += ["--title", title]
            bad = f"--title {title}" if title in TEX_BAD else None
        if draw(st.booleans()):
            argv.append("--overwrite")
        return Case(argv, {}, bad)
    if cmd == "eval":
        target = draw(st.sampled_from(["run", "copied", "pend", "mine", "afile"]))
        argv = ["eval", target, "--out", draw(st.sampled_from(["e_new", "afile", "run/eval", "ro/e"]))]
        if draw(st.booleans()):
            e = draw(st.sampled_from(ENV_BAD))
            argv += ["--env", e]
            bad = f"--env {e}"
        if target in ("copied", "mine", "afile"):
            bad = bad or f"eval of {target}"
        return Case(argv, {}, bad)
    target = draw(st.sampled_from(["run", "$x^$", "pend", "copied"]))
    if cmd == "plot-options":
        return Case(["plot-options", target], {}, None)
    argv = ["render", target, "--eval", f"{target}/eval"]
    fps = draw(st.sampled_from(["", "1e-300", "1e300", "30", "0.5"]))
    if fps:
        argv += ["--fps", fps]
        if fps in ("1e-300", "1e300"):
            bad = f"--fps {fps}"
    o = draw(st.sampled_from(["", "v.gif", "missing/v.gif", "v.mp4"]))
    if o:
        argv += ["--out", o]
        if o == "missing/v.gif":
            bad = bad or "a missing parent folder"
        if o == "v.mp4" and not _has("imageio_ffmpeg"):
            bad = bad or ".mp4 without imageio-ffmpeg"
    return Case(argv, {}, bad)


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def call(argv: list[str]) -> tuple[int, str, str, str | None]:
    """`oc-jax argv` in-process -> (status, stdout, stderr, the escaped exception's traceback)."""
    out, err = io.StringIO(), io.StringIO()
    escaped = None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 2
        except BaseException as e:  # noqa: BLE001 - a traceback reached the terminal
            import traceback

            escaped = "".join(traceback.format_exception(e))
            code = 1
    return code, out.getvalue(), err.getvalue(), escaped


def check(case: Case, world: Path, monkeypatch) -> None:
    monkeypatch.chdir(world)
    for k, v in (case.env or {}).items():
        monkeypatch.delenv(k, raising=False) if v is None else monkeypatch.setenv(k, v)
    for name, data in case.files.items():
        (world / name).write_bytes(data)
    before = snapshot(world)
    try:
        code, out, err, escaped = call(case.argv)
    finally:
        for name in case.files:
            (world / name).unlink(missing_ok=True)
    after = snapshot(world)
    for name in case.files:
        before.pop(name, None)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    what = f"argv={case.argv!r} bad={case.bad!r} status={code}\nstderr: {err[-3000:]}\n{escaped or ''}"
    assert escaped is None, what
    assert "Traceback" not in err + out, what
    allowed = {0, 2, 4} if case.argv[0] == "render" and not case.bad else {0, 2}
    assert code in allowed, what
    assert len(lines) <= 2, what
    if case.bad is not None:
        assert code == 2, "accepted: " + what
    if code == 2:
        assert after == before, f"{what}\nchanged: {sorted(set(after) ^ set(before))[:5]}"
    else:  # the next example sees the same world: what an accepted command wrote goes
        for n in sorted(set(after) - set(before), key=len, reverse=True):
            q = world / n
            if q.is_dir() and not q.is_symlink():
                shutil.rmtree(q)
            elif q.exists() or q.is_symlink():
                q.unlink()


SETTINGS = dict(deadline=None, derandomize=False,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large])


@settings(max_examples=100, **SETTINGS)
@given(case=cases())
def test_fuzz_cli_bounded(case, world, no_compile, monkeypatch):
    if os.geteuid() == 0 and any("ro/" in a for a in case.argv):
        return  # root writes into read-only folders
    check(case, world, monkeypatch)


@pytest.mark.fuzz
@settings(max_examples=3000, **SETTINGS)
@given(case=cases())
def test_fuzz_cli_long(case, world, no_compile, monkeypatch):
    if os.geteuid() == 0 and any("ro/" in a for a in case.argv):
        return
    check(case, world, monkeypatch)


# one known case of each class, so a regression names its class (the fuzzer finds them by chance)
KNOWN = [
    (["config", "--config", "dup.yaml"], {"dup.yaml": b"lr: 1e-3\nlr: 3e-4\n"}, "duplicate key 'lr'"),
    (["config", "--config", "deep.yaml"], {"deep.yaml": b"lr: " + b"[" * 20000 + b"]" * 20000},
     "nested"),
    (["config", "--set", "hidden_sizes=]]32,,32[["], {}, "'hidden_sizes'"),
    (["sweep", "s.yaml", "--set", *TINY_SET], {"s.yaml": b"grid: {lr: 1e-4}\n"}, "grid key 'lr'"),
    (["sweep", "--grid", "lr=1e-4,", "--set", *TINY_SET], {}, "grid 'lr=1e-4,'"),
    (["train", "--resume", "run", "--overwrite"], {}, "--overwrite"),
    (["config", "--set", "host_step_timeout=1e-9"], {}, "'host_step_timeout'"),
    (["train", "--set", *TINY_SET, "env=gym:Reacher-v2", "--out", "new"], {}, "Reacher-v2"),
    (["eval", "run", "--env", "gym:Hopper-v3", "--out", "e_new"], {}, "Hopper-v3"),
    (["eval", "copied", "--out", "e_new"], {}, "field 'seed'"),
    (["plot", "run", "--title", "$x^$", "--out", "new.png"], {}, "--title"),
    (["render", "pend", "--eval", "pend/eval", "--fps", "1e-300"], {}, "--fps"),
    (["render", "pend", "--eval", "pend/eval", "--out", "missing/v.gif"], {}, "missing"),
    (["train", "--set", *TINY_SET, "--out", "new", "--distributed"], {}, "--distributed"),
]


@pytest.mark.parametrize("argv, files, match", KNOWN, ids=[" ".join(a[:4])[:60] for a, _, _ in KNOWN])
def test_each_known_class_is_exit_2_one_line_naming_it(argv, files, match, world, no_compile,
                                                       monkeypatch):
    for k in ("JAX_COORDINATOR_ADDRESS", "SLURM_JOB_ID", "OMPI_COMM_WORLD_SIZE"):
        monkeypatch.delenv(k, raising=False)
    case = Case(argv, files, match)
    check(case, world, monkeypatch)
    for name, data in files.items():
        (world / name).write_bytes(data)
    try:
        code, _, err, _ = call(argv)
    finally:
        for name in files:
            (world / name).unlink(missing_ok=True)
    assert code == 2 and match in err, err


def test_plot_draws_tex_folder_names_as_text(world, no_compile, monkeypatch):
    """A run folder named like bad TeX is a legend and title as written, not an error."""
    monkeypatch.chdir(world)
    code, out, err, escaped = call(["plot", "run", "$x^$", "--out", "tex.png"])
    try:
        assert escaped is None and code == 0 and (world / "tex.png").is_file(), err + (escaped or "")
    finally:
        (world / "tex.png").unlink(missing_ok=True)


def test_an_unexpected_error_is_one_line_naming_where_and_the_crash_file(world, monkeypatch):
    """Anything the project did not foresee: exit 1, one line naming the exception, the code it
    came from and the file holding the full traceback."""
    from oc_jax import commands

    def broken(args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(commands, "reference", broken)
    code, out, err, escaped = call(["envs"])
    lines = err.splitlines()
    assert code == 1 and escaped is None and len(lines) == 1, err
    assert "ZeroDivisionError" in lines[0] and "oc_jax/" in lines[0], lines[0]
    path = re.search(r"full traceback in (\S+)$", lines[0]).group(1)
    try:
        assert "Traceback" in Path(path).read_text() and "broken" in Path(path).read_text()
    finally:
        Path(path).unlink()


@pytest.mark.parametrize("raised", ["MemoryError", "RecursionError"])
def test_out_of_memory_and_recursion_are_one_line(raised, world, monkeypatch):
    from oc_jax import commands

    def broken(args):
        raise {"MemoryError": MemoryError, "RecursionError": RecursionError}[raised]()

    monkeypatch.setattr(commands, "reference", broken)
    code, _, err, escaped = call(["envs"])
    assert code == 2 and escaped is None and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("code, reason", [(errno.ENOSPC, "disk full"), (errno.EDQUOT, "disk quota exceeded"),
                                          (errno.EFBIG, "file size limit reached")])
@pytest.mark.parametrize("how", ["raised", "wrapped", "told"])
def test_a_write_that_finds_no_space_is_exit_1_one_line_saying_what_is_kept(code, reason, how, world,
                                                                           monkeypatch):
    """Not bad input (the same command succeeds once there is space): exit 1 with one line naming
    the file, the reason and what is kept; found in the exception itself, in what a wrapper was
    raised from, or said by the writer that knew most (`folders.NoSpaceError`). A permission error
    stays exit 2. (Every command under a generated size limit: tests/test_fuzz_full_disk.py.)"""
    from oc_jax import commands
    from oc_jax.run import folders

    def broken(args):
        e = OSError(code, os.strerror(code), "out/x.json")
        if how == "raised":
            raise e
        if how == "told":
            raise folders.NoSpaceError(code, "out/x.json", "'out/x.json' is as it was")
        try:
            raise e
        except OSError:
            raise folders.RunDirError("run folder 'out': cannot be written") from None

    monkeypatch.setattr(commands, "reference", broken)
    code_, _, err, escaped = call(["envs"])
    lines = err.splitlines()
    assert code_ == 1 and escaped is None and len(lines) == 1, err
    assert lines[0].startswith(f"oc-jax: error: no space left writing 'out/x.json' ({reason}); "
                               "nothing was lost: "), lines[0]
    assert lines[0].endswith("'out/x.json' is as it was" if how == "told" else "run the command again")

    def denied(args):
        raise PermissionError(errno.EACCES, "Permission denied", "out/x.json")

    monkeypatch.setattr(commands, "reference", denied)
    code_, _, err, _ = call(["envs"])
    assert code_ == 2 and err.strip() == "oc-jax: error: 'out/x.json': Permission denied", err


def test_the_compilation_caches_failures_are_one_note(world, monkeypatch):
    """jax warns (two lines each) for every cache entry it cannot write (`--compile-cache` on a full
    disk) or read (an entry a full disk left partial, which jax never replaces): one note for
    them all, and the command goes on."""
    import warnings

    from oc_jax import commands

    def warns(args):
        for what, why in (("writing", "OSError: [Errno 27] File too large"), ("reading", "error: "
                          "Error -5 while decompressing data: incomplete or truncated stream")):
            for module in ("jit_init", "jit_train_chunk"):
                warnings.warn(f"Error {what} persistent compilation cache entry for '{module}': {why}",
                              stacklevel=1)
        return 0

    monkeypatch.setattr(commands, "reference", warns)
    code, _, err, escaped = call(["envs"])
    assert code == 0 and escaped is None and len(err.splitlines()) == 1, err
    assert err.startswith("oc-jax: note: the compilation cache could not be written (OSError: [Errno "
                          "27] File too large); the programs compile without it"), err


# --- real processes -------------------------------------------------------------------------------
def _proc(args: list[str], cwd: Path, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **kw.pop("env", {})}
    return subprocess.Popen([sys.executable, "-m", *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, **kw)


def test_a_closed_stdout_pipe_is_exit_0_and_quiet(tmp_path):
    """`oc-jax envs | head -c 10`: the reader leaves early; the command ends 0, nothing on stderr."""
    p = _proc(["oc_jax", "envs"], tmp_path)
    p.stdout.read(10)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0 and err == "", err


@pytest.mark.parametrize("args, match", [
    (["oc_jax", "train", "--set", "env=HalfCheetah-v5", "--out", "afile"], "afile"),
    pytest.param(["oc_jax", "train", "--set", "env=gym:Reacher-v2", "--out", "r"], "Reacher-v2",
                 marks=pytest.mark.slow),
    pytest.param(["experiments.studies.option_search", "select", "nowhere"], "nowhere",
                 marks=pytest.mark.slow),
])
def test_noise_of_the_libraries_stays_off_the_terminal_and_out_of_the_folder(args, match, tmp_path):
    """HalfCheetah-v5 (MuJoCo's 'settotalmass' warning and MUJOCO_LOG.TXT), a v2 gymnasium id
    (its DeprecationWarning, then an ImportError) and an experiments script on a missing folder:
    one line each, nothing written into the working folder."""
    (tmp_path / "afile").write_text("mine\n")
    p = _proc(args, tmp_path)
    out, err = p.communicate(timeout=300)
    err = err.decode()
    assert p.returncode == 2 and len(err.splitlines()) == 1 and match in err, (args, err)
    assert sorted(os.listdir(tmp_path)) == ["afile"], (args, os.listdir(tmp_path))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_start_up_is_128_plus_n_one_line(sig, tmp_path):
    p = _proc(["oc_jax", "train", "--set", *TINY_SET, "lr=-1", "--out", "r"], tmp_path)
    time.sleep(1.0)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    err = err.decode()
    assert p.returncode in (128 + sig, 2) and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_every_entry_point_runs_inside_the_error_boundary():
    """Each `python -m experiments....` main (and `oc-jax`) ends through `oc_jax.boundary.run_main`."""
    skip = {ROOT / "oc_jax/report/render.py", ROOT / "oc_jax/report/reference.py"}  # a child; a doc tool
    mains = [p for p in sorted((ROOT / "experiments").rglob("*.py")) + sorted((ROOT / "oc_jax").rglob("*.py"))
             if 'if __name__ == "__main__"' in p.read_text() and p not in skip]
    assert len(mains) >= 10
    for p in mains:
        block = p.read_text().split('if __name__ == "__main__"', 1)[1]
        assert "run_main(" in block or p.name == "cli.py", p
    assert "run_main(" in (ROOT / "oc_jax/cli.py").read_text()
