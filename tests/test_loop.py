"""The host loop (oc_jax/run/loop.py) on a pure-numpy driver: run folder, --overwrite, rollback,
signals between phases, resume trimming and finished runs -- no compile, so these run in seconds."""

import hashlib
import json
import os
import signal
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from oc_jax.cli import main
from oc_jax.core.config import Config
from oc_jax.report.plots import plot_curve
from oc_jax.run import checkpoint, folders, loop

CFG = Config(env="probe_counter", num_envs=4, horizon=8, total_steps=8 * 6, iters_per_chunk=1,
             num_minibatches=4, hidden_sizes=(8,), checkpoint_every=2)


class CountingDriver:
    """B = 2 elements; chunk k logs episode_return = k + element, loss/critic = 0 (or NaN once
    `nan_at` is reached); `fail_at` raises; `start` can block until `release` is set."""

    unit = "chunk"
    stop_scale = 1

    def __init__(self, config=CFG, fail_at=None, nan_at=None, on_chunk=None):
        self.config, self.seeds = config, [0, 1]
        self.n_chunks = config.num_iterations // config.chunk_iterations
        self.steps_per_chunk = config.chunk_iterations * config.horizon
        self.checkpoint_every = config.checkpoint_every
        self.desc, self.title, self.compile_seconds = "fake", "fake", 0.0
        self.fail_at, self.nan_at, self.hook = fail_at, nan_at, on_chunk
        self.started, self.release = threading.Event(), None
        self.closed = False

    def check(self, out):
        if out is not None:
            checkpoint.check_config(checkpoint.read_meta(out), self.config, out)

    def start(self):
        self.started.set()
        if self.release is not None:
            self.release.wait(30)
        return {"k": np.zeros(2, np.int64)}

    def restore(self, out):
        state, meta = checkpoint.restore(out, {"k": jax.ShapeDtypeStruct((2,), np.int64)})
        return {"k": np.asarray(state["k"])}, {**meta, "step": meta["chunk"]}

    def chunk(self, state):
        k = int(state["k"][0]) + 1
        if self.hook is not None:
            self.hook(k)
        if self.fail_at == k:
            raise RuntimeError("simulated driver failure")
        bad = self.nan_at is not None and k >= self.nan_at
        metrics = {"env_steps": np.full((2, 1), k * self.steps_per_chunk),
                   "episode_return": np.array([[k], [k + 1.0]]),
                   "loss/critic": np.full((2, 1), np.nan if bad else 0.0)}
        return {"k": state["k"] + 1}, metrics, loop.finite_by_seed(metrics, np.ones(2, bool))

    def save(self, out, step, state, meta):
        checkpoint.save(out, step, state, {"chunk": step, **meta})

    def summary(self, start, resumed):
        return {"resumed_from_chunk": start if resumed else None}

    def close(self):
        self.closed = True


def tree_hash(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def old_run(path: Path) -> dict[str, str]:
    """A finished run folder to be replaced (marker, config.yaml + metrics.jsonl + checkpoints/)."""
    (path / "checkpoints" / "3").mkdir(parents=True)
    folders.write_marker(path, "run")  # and what oc-jax wrote, recorded in its manifest
    folders.write_text(path / "config.yaml", "env: probe_counter\n")
    folders.write_text(path / "metrics.jsonl", '{"seed": 0, "env_steps": 8}\n')
    folders.write_bytes(path / "checkpoints" / "3" / "blob", os.urandom(64))
    return tree_hash(path)


def test_a_run_writes_rows_checkpoints_summary_and_closes_the_driver(tmp_path):
    d = CountingDriver()
    s = loop.train(d, tmp_path / "r", progress=False, curve=plot_curve)
    rows = [json.loads(x) for x in (tmp_path / "r/metrics.jsonl").read_text().splitlines()]
    assert [(r["seed"], r["env_steps"]) for r in rows[:4]] == [(0, 8), (1, 8), (0, 16), (1, 16)]
    assert len(rows) == 2 * 6 and s["env_steps_per_seed"] == 48 and s["final_return"] == {0: 6.0, 1: 7.0}
    assert checkpoint.latest(tmp_path / "r") == 6 and d.closed
    assert json.loads((tmp_path / "r/summary.json").read_text())["seeds"] == [0, 1]
    assert yaml.safe_load((tmp_path / "r/config.yaml").read_text())["horizon"] == 8
    assert (tmp_path / "r/reward_curve.png").is_file()


def test_overwrite_refuses_a_folder_that_is_not_an_oc_jax_folder(tmp_path, capsys):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("my notes\n")
    (notes / "config.yaml").write_text("not a run: no metrics, no checkpoints\n")
    before = tree_hash(notes)
    with pytest.raises(folders.RunDirError, match="is not an oc-jax run or sweep folder"):
        loop.train(CountingDriver(), notes, overwrite=True, progress=False)
    assert main(["train", "--out", str(notes), "--overwrite", "--no-progress", "--set",
                 "env=probe_counter", "num_envs=4", "horizon=8", "num_minibatches=4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an oc-jax run or sweep folder" in err
    assert tree_hash(notes) == before and sorted(os.listdir(tmp_path)) == ["notes"]
    plain = tmp_path / "file.txt"
    plain.write_text("x")
    with pytest.raises(folders.RunDirError, match="a file"):
        folders.claim_folder(plain, overwrite=True)
    assert plain.read_text() == "x"


@pytest.mark.parametrize("how", ["exception", "non-finite"])
def test_a_failed_replacement_puts_the_old_run_back_bit_for_bit(tmp_path, how):
    out = tmp_path / "run"
    out.mkdir()
    before = old_run(out)
    aside = tmp_path / f".run.replaced-{os.getpid()}"

    def kept_aside(k):  # while the new run has no checkpoint, the old one waits beside it
        assert tree_hash(aside) == before

    d = CountingDriver(fail_at=1, on_chunk=kept_aside) if how == "exception" else \
        CountingDriver(nan_at=1, on_chunk=kept_aside)
    with pytest.raises(RuntimeError, match="simulated" if how == "exception" else "non-finite"):
        loop.train(d, out, overwrite=True, progress=False)
    assert tree_hash(out) == before and sorted(os.listdir(tmp_path)) == ["run"] and d.closed


def test_the_replaced_run_is_deleted_only_after_the_first_checkpoint(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    before = old_run(out)
    aside = tmp_path / f".run.replaced-{os.getpid()}"
    seen = {}

    def look(k):
        seen[k] = aside.exists() and tree_hash(aside) == before

    loop.train(CountingDriver(on_chunk=look), out, overwrite=True, progress=False)
    assert seen == {1: True, 2: True, 3: False, 4: False, 5: False, 6: False}  # checkpoint 2 first
    assert not aside.exists() and checkpoint.latest(out) == 6


@pytest.mark.parametrize("replace", [False, True])
def test_a_signal_during_the_compile_rolls_the_folder_back_at_once(tmp_path, replace):
    out = tmp_path / "deep" / "run" if not replace else tmp_path / "run"
    before = None
    if replace:
        out.mkdir()
        before = old_run(out)
    d = CountingDriver()
    d.release = threading.Event()  # start() blocks as a long compile would
    handler = signal.getsignal(signal.SIGINT)

    def signal_when_compiling():
        d.started.wait(30)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=signal_when_compiling).start()
    t0 = time.perf_counter()
    with pytest.raises(loop.Interrupted) as e:
        loop.train(d, out, overwrite=replace, progress=False)
    d.release.set()
    assert e.value.signum == signal.SIGINT and e.value.worker is not None
    assert time.perf_counter() - t0 < 10  # not waiting for the "compile" to finish
    if replace:
        assert tree_hash(out) == before and sorted(os.listdir(tmp_path)) == ["run"]
    else:
        assert os.listdir(tmp_path) == []  # the parent it created went too
    assert signal.getsignal(signal.SIGINT) is handler  # the loop's handlers are gone


def test_a_signal_in_training_checkpoints_and_resume_trims_and_continues_bit_identically(tmp_path):
    loop.train(CountingDriver(), tmp_path / "a", progress=False)

    def sigterm_at_3(k):
        if k == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    s = loop.train(CountingDriver(on_chunk=sigterm_at_3), tmp_path / "b", progress=False)
    assert s["interrupted"] == signal.SIGTERM and checkpoint.latest(tmp_path / "b") == 3
    assert not (tmp_path / "b/summary.json").exists()
    with open(tmp_path / "b/metrics.jsonl", "a") as f:  # as if killed after logging chunk 4
        f.write('{"seed": 0, "env_steps": 32}\n{"seed": 1, "env_')
    s = loop.train(CountingDriver(), tmp_path / "b", resume=True, progress=False)
    assert s["resumed_from_chunk"] == 3
    assert (tmp_path / "a/metrics.jsonl").read_bytes() == (tmp_path / "b/metrics.jsonl").read_bytes()


def test_resume_of_a_finished_run_changes_nothing(tmp_path, capsys):
    loop.train(CountingDriver(), tmp_path / "r", progress=False)
    before = tree_hash(tmp_path / "r")
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "r").rglob("*")}
    with pytest.raises(loop.Finished, match="already finished"):
        loop.train(CountingDriver(), tmp_path / "r", resume=True, progress=False)
    assert tree_hash(tmp_path / "r") == before
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "r").rglob("*")} == stamps


def test_a_run_whose_folder_is_deleted_stops_with_one_line(tmp_path):
    import shutil

    out = tmp_path / "r"

    def delete(k):  # the user removes the run folder while it trains
        if k == 3:
            shutil.rmtree(out)

    d = CountingDriver(on_chunk=delete)
    with pytest.raises(folders.RunDirError, match="was deleted, replaced or made unwritable") as e:
        loop.train(d, out, progress=False)
    assert "\n" not in str(e.value) and not out.exists() and d.closed
    assert sorted(os.listdir(tmp_path)) == []  # nothing recreated, nothing written elsewhere
