"""The CLI fuzzer's full-disk state: every command that writes, run as a real process whose writes
fail past a size drawn by hypothesis, over a world of finished and interrupted runs, an
evaluation, figures, a sweep and files of the user's.

The limit: `resource.setrlimit(RLIMIT_FSIZE, (N, N))` in the child's `preexec_fn`. Python ignores
SIGXFSZ, so a write that would make any file larger than N bytes fails with EFBIG, as a write to a
full disk fails with ENOSPC: the same OSError through the same code, on an unprivileged machine with
no mount. N runs from a few bytes to past the largest file the command writes, so the failure
lands at every kind of write: the marker, the manifest, config.yaml, metrics rows, a log line, a
checkpoint, summary.json, an evaluation's files, a figure, a sweep's cells.

For every generated case (`check`):

- the exit status is 0 or 1 (none of the inputs is bad: a 2 would be a full disk reported as bad
  input), 1 only with the one line `oc-jax: error: no space left writing '...' (...); nothing was
  lost: ...`; at most 2 stderr lines and no traceback;
- no file that was not oc-jax's before the command (not in its folder's manifest, or changed
  since) was changed or deleted; every marked folder holds only what its manifest lists (the
  bookkeeping survived the failure: `folders.first_foreign`), and no temporary is left behind;
- what was there before is intact, checked with the limit lifted: a run left by `train` resumes
  (`oc-jax train --resume`) to exit 0 with the metrics of the uninterrupted run, or (before its
  first checkpoint) is gone, or put back bit for bit when it replaced one; a sweep resumes to the
  cells of an uninterrupted sweep; an evaluation folder, a figure or a plots folder holds the
  files there before or the whole new ones, bit for bit (the commands are deterministic).

`test_full_disk_bounded` runs in the default suite (a few examples); `test_full_disk_long` runs
many more: `python -m pytest -m fuzz tests/test_fuzz_full_disk.py`. The in-process fuzzer of the
other states (bad input, foreign files, read-only folders) is tests/test_fuzz_cli.py.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[1]
SETS = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "total_steps=256",
        "iters_per_chunk=1", "episode_length=10", "hidden_sizes=[8]", "update_epochs=1",
        "checkpoint_every=1"]
LINE = re.compile(r"^oc-jax: error: no space left writing '(?P<path>.+)' \((disk full|disk quota "
                  r"exceeded|file size limit reached)\); nothing was lost: (?P<kept>.+)$")
pytestmark = pytest.mark.xdist_group("fuzz_full_disk")

# the commands, each as it is run in a copy of the world (its working folder)
COMMANDS = {
    "train": ["train", "--no-progress", "--out", "new", "--set", *SETS],
    # with a compilation cache of its own, written under the limit too (jax writes its entries in
    # place: one it could not finish stays partial)
    "train --compile-cache": ["train", "--no-progress", "--out", "new", "--compile-cache", "cc",
                              "--set", *SETS],
    "train --overwrite": ["train", "--no-progress", "--out", "done", "--overwrite", "--set", *SETS],
    "train --resume": ["train", "--no-progress", "--resume", "part"],
    "eval": ["eval", "done", "--out", "e2"],
    "eval --overwrite": ["eval", "done", "--overwrite"],
    "plot": ["plot", "done", "--out", "new.png"],
    "plot --overwrite": ["plot", "done", "--out", "c.png", "--overwrite"],
    "plot-options": ["plot-options", "done"],
    "render": ["render", "done", "--overwrite"],
    "sweep": ["sweep", "--no-progress", "--out", "sw2", "--options", "1", "--set", *SETS],
    "sweep --overwrite": ["sweep", "--no-progress", "--out", "sw", "--options", "1", "--overwrite",
                          "--set", *SETS],
}

# the world, built without a limit in one process (one import); the programs it compiles go to the
# suite's compilation cache (tests/conftest.py), which the children read and never write (a cache
# entry written under the limit would fail with the cache's own warning: `_env`)
BUILD = textwrap.dedent("""
    import sys
    from oc_jax.cli import main
    from oc_jax.core.config import load
    from oc_jax.report.plots import plot_curve
    from oc_jax.run.runner import run
    sets = sys.argv[2:]
    def ok(argv):
        assert main(argv) == 0, argv
    if sys.argv[1] == "sweep":
        ok(["sweep", "--no-progress", "--out", "sw", "--options", "1", "--set", *sets])
        sys.exit(0)
    ok(["train", "--no-progress", "--out", "done", "--set", *sets])
    run(load("done/config.yaml"), "part", progress=False, stop_after=2, curve=plot_curve)
    ok(["eval", "done"])
    ok(["render", "done"])
    ok(["plot-options", "done"])
    ok(["plot", "done", "--out", "c.png"])
""")


def _env(world: Path, limited: bool = False) -> dict[str, str]:
    """The children's environment: this checkout, no bytecode written, the world's matplotlib
    cache; `limited`: the compilation cache read only (no program compiles long enough to be
    written)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONDONTWRITEBYTECODE": "1",
           "MPLCONFIGDIR": str(world.parent / "mpl")}
    return {**env, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1e9"} if limited else env


def oc_jax(argv: list[str], cwd: Path, env: dict[str, str], limit: int | None = None
           ) -> subprocess.CompletedProcess:
    """`oc-jax argv` in a child process whose files cannot grow past `limit` bytes."""
    def preexec() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([sys.executable, "-m", "oc_jax", *argv], cwd=cwd, env=env, text=True,
                          capture_output=True, timeout=600, preexec_fn=None if limit is None else preexec)


def build(root: Path, what: str = "runs") -> None:
    """The world's `what` ("runs": everything but the sweep; "sweep") in folder `root`."""
    r = subprocess.run([sys.executable, "-c", BUILD, what, *SETS], cwd=root, env=_env(root),
                       text=True, capture_output=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """done (a finished run: its evaluation, the render of episode 0, its plots), part (the same
    run stopped after 2 of its 4 checkpoints), c.png (a figure), and the user's files: afile and
    mine/ (a folder that looks like a run folder). The sweep is `sweep_world`'s."""
    root = tmp_path_factory.mktemp("full_disk") / "world"
    root.mkdir()
    (root.parent / "mpl").mkdir()
    build(root)
    (root / "afile").write_text("a file of mine\n")
    (root / "mine").mkdir()
    (root / "mine" / "config.yaml").write_text("env: probe_counter\n")
    (root / "mine" / "NOTES.txt").write_text("my notes\n")
    return root


def snapshot(root: Path) -> dict[str, tuple[int, str, int]]:
    """{relative path: (size, sha256, mtime_ns)} of every file under `root`."""
    out = {}
    for d, _, files in os.walk(root):
        for n in files:
            p = Path(d) / n
            if p.is_symlink():
                continue
            st_ = p.stat()
            out[p.relative_to(root).as_posix()] = (st_.st_size, hashlib.sha256(p.read_bytes()).hexdigest(),
                                                   st_.st_mtime_ns)
    return out


def _bytes(snap: dict[str, tuple[int, str, int]], under: str) -> dict[str, str]:
    """{path below `under`: sha256} of the files of `snap` below folder `under` (its own
    bookkeeping left out: the lock, the marker's random id, the manifest's history)."""
    return {k[len(under) + 1:]: v[1] for k, v in snap.items() if k.startswith(under + "/")
            and Path(k).name not in folders.OWN_NAMES}


def _marked_folders(root: Path) -> list[Path]:
    return sorted(Path(d) for d, _, files in os.walk(root) if folders.MARKER in files)


def _metrics(d: Path) -> list[dict]:
    return [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]


def _cells(sweep: Path) -> list[list[str]]:
    """cells.csv without its timings."""
    rows = list(csv.reader((sweep / "cells.csv").read_text().splitlines()))
    keep = [i for i, k in enumerate(rows[0]) if "seconds" not in k and k != "steps_per_second"]
    return [[r[i] for i in keep] for r in rows]


def where(line: str) -> str:
    """The kind of write a no-space line names (hypothesis' statistics)."""
    m = LINE.match(line)
    name = m.group("path") if m else ""
    for part, kind in (("/checkpoints/", "checkpoint"), (".oc-jax.files", "manifest"),
                       ("/cells/", "sweep cell"), ("/groups/", "sweep group"), ("/logs/", "log"),
                       ("/plots/", "plots")):
        if part in name:
            return kind
    return Path(name).name or "?"


def check(world: Path, case: Path, name: str, limit: int) -> None:
    """Run command `name` under `limit` in a fresh copy of `world` at `case`; then the contract
    (module docstring)."""
    shutil.copytree(world, case, symlinks=True)
    env = _env(world)
    before = snapshot(case)
    foreign = {k for k in before if Path(k).name not in folders.OWN_NAMES  # oc-jax's bookkeeping
               and folders.file_status(case / k) is not None}
    r = oc_jax(COMMANDS[name], case, _env(world, limited=True), limit)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    what = f"{name} under {limit} bytes: status {r.returncode}\nstderr: {r.stderr[-3000:]}"
    assert r.returncode in (0, 1), what
    assert "Traceback" not in r.stderr + r.stdout and len(lines) <= 2, what
    if r.returncode == 1:
        assert LINE.match(lines[-1]), what
        event(f"{name}: failed writing {where(lines[-1])}")
    else:
        event(f"{name}: done")
    after = snapshot(case)
    changed = sorted(k for k in foreign if after.get(k) != before[k])
    assert not changed, f"{what}\nfiles not oc-jax's were changed or deleted: {changed}"
    for d in _marked_folders(case):
        found = folders.first_foreign(d)
        assert found is None, f"{what}\n{found[0]} is {found[1]}"
    made = set(os.listdir(case)) - set(os.listdir(world))
    assert made <= {"new", "e2", "new.png", "sw2", "cc"}, f"{what}\nwritten beside the outputs: {made}"
    left = [k for k in after if re.search(r"(^|/)\.[^/]+\.(tmp|staged|old)-\d+-|\.replaced-\d+|"
                                          r"orbax-checkpoint-tmp", k)]
    assert not left, f"{what}\ntemporaries left: {left}"
    _intact(world, case, name, r, before, env, what)


def _intact(world: Path, case: Path, name: str, r: subprocess.CompletedProcess,
            before: dict[str, tuple[int, str, int]], env: dict[str, str], what: str) -> None:
    """What was there before is intact, checked with the limit lifted."""
    now = snapshot(case)
    ref = snapshot(world)
    reference = _metrics(world / "done")
    if name.startswith("train"):
        out = {"train": "new", "train --compile-cache": "new", "train --overwrite": "done",
               "train --resume": "part"}[name]
        d = case / out
        if name == "train --overwrite" and _bytes(now, "done") == _bytes(before, "done"):
            assert r.returncode == 1, what  # put back as it was (no checkpoint had been written)
            return
        if not d.exists():
            assert name in ("train", "train --compile-cache") and r.returncode == 1, what
            return
        if r.returncode == 1:
            again = oc_jax(["train", "--no-progress", "--resume", out], case, env)
            assert again.returncode == 0, f"{what}\nthe resume: {again.stderr[-2000:]}"
        assert _metrics(d) == reference, what
        for f in ("summary.json", "reward_curve.png"):
            assert (d / f).is_file(), f"{what}\n{f} missing after the resume"
        return
    if name.startswith("sweep"):
        out = {"sweep": "sw2", "sweep --overwrite": "sw"}[name]
        if name == "sweep --overwrite" and _bytes(now, "sw") == _bytes(before, "sw"):
            return
        if not (case / out).exists():
            assert name == "sweep" and r.returncode == 1, what
            return
        if r.returncode == 1:
            again = oc_jax(["sweep", "--no-progress", "--resume", out], case, env)
            assert again.returncode == 0, f"{what}\nthe resume: {again.stderr[-2000:]}"
        done, refd = snapshot(case / out), snapshot(world / "sw")
        for k, v in refd.items():
            if k.endswith(("metrics.jsonl", "curves.png")):
                assert done.get(k, (0, ""))[1] == v[1], f"{what}\n{k} differs after the resume"
        assert _cells(case / out) == _cells(world / "sw"), what
        return
    # an evaluation, a figure, the plots: the old files or the whole new ones
    outs = {"eval": ("e2", "done/eval"), "eval --overwrite": ("done/eval", "done/eval"),
            "plot": ("new.png", "c.png"), "plot --overwrite": ("c.png", "c.png"),
            "plot-options": ("done/plots", "done/plots"), "render": ("done/eval", "done/eval")}
    out, like = outs[name]
    if out.endswith(".png"):
        got = now.get(out, (0, None))[1]
        assert got in (before.get(out, (0, None))[1], ref[like][1]), f"{what}\n{out} is neither"
        assert r.returncode == 1 or got == ref[like][1], what
        return
    old, new, got = _bytes(before, out), _bytes(ref, like), _bytes(now, out)
    if name.startswith("eval"):  # a new evaluation holds no render
        new = {k: v for k, v in new.items() if not k.endswith("_timeline.png")}
    if name in ("plot-options", "render"):  # file by file: each the old one or the new one
        for k in set(old) | set(new) | set(got):
            assert got.get(k) in (old.get(k), new.get(k)), f"{what}\n{out}/{k} is neither"
        return
    assert got in (old, new), f"{what}\n{out} is neither the old evaluation nor a whole new one"
    assert r.returncode == 1 or got == new, what


def limits(name: str, world: Path) -> st.SearchStrategy[int]:
    """From a few bytes to a little past the largest file `name` writes (the world's copy of its
    output; a run folder's manifest for train and sweep)."""
    big = {"train": "done", "train --compile-cache": "done", "train --overwrite": "done",
           "train --resume": "done", "eval": "done/eval", "eval --overwrite": "done/eval",
           "plot": "c.png", "plot --overwrite": "c.png", "plot-options": "done/plots",
           "render": "done/eval", "sweep": "sw", "sweep --overwrite": "sw"}[name]
    p = world / big
    top = p.stat().st_size if p.is_file() else max(q.stat().st_size for q in p.rglob("*") if q.is_file())
    return st.one_of(st.integers(1, 400), st.integers(1, top + top // 10 + 1))


@st.composite
def cases(draw, world: Path, names: list[str]) -> tuple[str, int]:
    name = draw(st.sampled_from(names))
    return name, draw(limits(name, world))


# no shrinking: each example is a process (seconds); the failing case is reported as generated
SETTINGS = dict(deadline=None, derandomize=False, phases=[Phase.explicit, Phase.reuse, Phase.generate],
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def sweep_world(world):
    """The world and sw (a sweep of one cell, as `oc-jax sweep --options 1` writes it)."""
    build(world, "sweep")
    return world


def fuzz(world: Path, tmp_path: Path, names: list[str], examples: int) -> None:
    """`examples` generated cases of the commands `names`, each in a fresh copy of `world`."""
    n = iter(range(10**6))

    @settings(max_examples=examples, **SETTINGS)
    @given(case=cases(world, names))
    def one(case):
        d = tmp_path / f"case{next(n)}"
        try:
            check(world, d, *case)
        finally:
            shutil.rmtree(d, ignore_errors=True)

    one()


# the default suite: one generated limit for each of a few commands (the runs' replace and
# resume, an evaluation's replace, a figure's replace)
BOUNDED = ["train --overwrite", "train --resume", "eval --overwrite", "plot --overwrite"]


@pytest.mark.parametrize("name", BOUNDED)
def test_full_disk_bounded(name, world, tmp_path):
    fuzz(world, tmp_path, [name], examples=1)


@pytest.mark.fuzz
def test_full_disk_long(sweep_world, tmp_path):
    fuzz(sweep_world, tmp_path, sorted(COMMANDS), examples=150)
