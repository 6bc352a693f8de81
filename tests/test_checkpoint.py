"""Checkpoint / resume: bit-identical continuation, signals, numerical faults, bad checkpoints."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.cli import main
from oc_jax.core.config import Config
from oc_jax.core.train import make_train, seed_keys
from oc_jax.run import checkpoint, drivers, folders, runner
from oc_jax.run.loop import NumericalError

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(env="probe_counter", num_envs=4, horizon=64, num_minibatches=4, total_steps=64 * 8,
             iters_per_chunk=2, episode_length=10, hidden_sizes=(8,), num_seeds=2, checkpoint_every=1)
SET = ["env=probe_counter", "num_envs=4", "horizon=64", "num_minibatches=4", "iters_per_chunk=1",
       "episode_length=10", "hidden_sizes=[8]", "checkpoint_every=1"]


def final_state(run_dir, cfg):
    tr = make_train(cfg)
    abstract = jax.eval_shape(jax.vmap(tr.init, in_axes=(0, None)), seed_keys(0, cfg.num_seeds),
                              cfg.hparams())
    return drivers.restore_device(run_dir, abstract)


def test_interrupted_then_resumed_equals_uninterrupted(tmp_path):
    cfg = Config(**SMALL)
    runner.run(cfg, tmp_path / "a", progress=False)
    part = runner.run(cfg, tmp_path / "b", progress=False, stop_after=2)
    assert part["interrupted"] == 0 and part["env_steps_per_seed"] == 2 * 128
    assert checkpoint.latest(tmp_path / "b") == 2
    runner.run(cfg, tmp_path / "b", progress=False, resume=True)
    rows_a = (tmp_path / "a/metrics.jsonl").read_text()
    rows_b = (tmp_path / "b/metrics.jsonl").read_text()
    assert rows_a == rows_b and len(rows_a.splitlines()) == 2 * 8
    (sa, ma), (sb, mb) = final_state(tmp_path / "a", cfg), final_state(tmp_path / "b", cfg)
    assert ma["step"] == mb["step"] == 4 and ma["format"] == checkpoint.FORMAT
    for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # --resume on the finished run: one line, exit 0, no file touched (no compile either)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "a").rglob("*")}
    assert main(["train", "--resume", str(tmp_path / "a")]) == 0
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "a").rglob("*")} == stamps


def as_legacy(run_dir, cfg):
    """Rewrite the latest checkpoint of device run `run_dir` as the code before the schema wrote it:
    the whole vmapped TrainState as one `state` item, array by array, the agent part beside it,
    meta with "chunk" and "num_leaves" (no "format")."""
    import shutil

    import orbax.checkpoint as ocp

    state, meta = final_state(run_dir, cfg)
    host = jax.tree.map(np.asarray, state)
    leaves = {str(i): x for i, x in enumerate(jax.tree.leaves(host)) if x.size > 0}
    old = {"chunk": meta["step"], "env_steps": meta["env_steps"], "metric_rows": meta["metric_rows"],
           "config": meta["config"], "num_leaves": len(jax.tree.leaves(host))}
    ckpt = run_dir / checkpoint.CKPT_DIR
    shutil.rmtree(ckpt)
    options = ocp.CheckpointManagerOptions(create=True, enable_async_checkpointing=False)
    with ocp.CheckpointManager(ckpt.absolute(), options=options) as m:
        m.save(meta["step"], args=ocp.args.Composite(
            state=ocp.args.StandardSave(leaves), meta=ocp.args.JsonSave(old),
            agent=ocp.args.StandardSave(checkpoint.agent_part(host.params, host.actor.norm))))
        m.wait_until_finished()
    for f in ckpt.rglob("*"):  # written by oc-jax, as it was then
        if f.is_file():
            folders.record_file(f)


def test_a_checkpoint_written_before_the_schema_resumes_bit_identically(tmp_path):
    """A device run cut off by the code before the schema (its checkpoint in the legacy layout; a
    sweep group's too) resumes through the legacy reader to the uninterrupted run, bit for bit."""
    cfg = Config(**SMALL)
    runner.run(cfg, tmp_path / "a", progress=False)
    runner.run(cfg, tmp_path / "b", progress=False, stop_after=2)
    as_legacy(tmp_path / "b", cfg)
    assert checkpoint.is_legacy(checkpoint.read_meta(tmp_path / "b"))
    assert main(["train", "--resume", str(tmp_path / "b"), "--no-progress"]) == 0
    rows_a = (tmp_path / "a/metrics.jsonl").read_text()
    assert rows_a == (tmp_path / "b/metrics.jsonl").read_text() and len(rows_a.splitlines()) == 2 * 8
    (sa, _), (sb, mb) = final_state(tmp_path / "a", cfg), final_state(tmp_path / "b", cfg)
    assert mb["format"] == checkpoint.FORMAT and mb["step"] == 4  # the resume writes the schema
    for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_every_driver_writes_one_schema(tmp_path):
    """agent, learner, extras and meta: the same items and learner fields, a seed axis on every leaf,
    for the device driver (env states in its extras) and the host driver (its pool's record)."""
    import orbax.checkpoint as ocp

    cfg = Config(**SMALL)
    runner.run(cfg, tmp_path / "dev", progress=False, stop_after=1)
    host = Config(env="gym:Pendulum-v1", num_envs=2, horizon=32, total_steps=32 * 2, update_epochs=1,
                  num_minibatches=2, hidden_sizes=(8,), episode_length=13, iters_per_chunk=1)
    runner.run(host, tmp_path / "host", progress=False)
    got = {}
    for name, seeds in (("dev", cfg.num_seeds), ("host", 1)):
        run = tmp_path / name
        step = checkpoint.latest(run)
        assert sorted(p.name for p in (run / checkpoint.CKPT_DIR / str(step)).iterdir()
                      if p.is_dir()) == ["agent", "extras", "learner", "meta"]
        meta = checkpoint.read_meta(run)
        assert meta["format"] == checkpoint.FORMAT and meta["step"] == step
        with ocp.CheckpointManager((run / checkpoint.CKPT_DIR).absolute()) as m:
            out = m.restore(step, args=ocp.args.Composite(agent=ocp.args.StandardRestore()))
        assert {len(x) for x in jax.tree.leaves(out["agent"])} == {seeds}
        got[name] = meta
    assert (got["dev"]["driver"], got["host"]["driver"]) == ("device", "host")
    assert got["dev"]["items"]["learner"] == got["host"]["items"]["learner"]  # one structure
    assert "pool" in got["host"] and "pool" not in got["dev"]


def test_resume_without_checkpoint_and_with_corrupt_checkpoint_fail_clearly(tmp_path, capsys):
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text("env: probe_counter\n")
    assert main(["train", "--resume", str(run_dir)]) == 2
    assert "has no checkpoint to resume from" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "nowhere")]) == 2
    assert "is not a run folder" in capsys.readouterr().err

    cfg = Config(**SMALL)
    runner.run(cfg, tmp_path / "c", progress=False, stop_after=1)
    for f in (tmp_path / "c" / checkpoint.CKPT_DIR).rglob("*"):
        if f.is_file() and checkpoint.LEARNER in f.parts and f.stat().st_size > 0:
            f.write_bytes(b"garbage")
    # its manifest's hashes catch the corruption before the checkpoint library reads a byte
    with pytest.raises(folders.ForeignFileError, match="changed since oc-jax wrote it"):
        runner.run(cfg, tmp_path / "c", progress=False, resume=True)
    for f in (tmp_path / "c" / checkpoint.CKPT_DIR).rglob("*"):  # the garbage recorded as oc-jax's:
        if f.is_file():
            folders.record_file(f)
    with pytest.raises(checkpoint.CheckpointError, match="cannot be restored"):
        runner.run(cfg, tmp_path / "c", progress=False, resume=True)


def test_resume_refuses_a_checkpoint_from_another_config(tmp_path):
    cfg = Config(**SMALL)
    runner.run(cfg, tmp_path / "d", progress=False, stop_after=1)
    (tmp_path / "d/config.yaml").write_text((tmp_path / "d/config.yaml").read_text()
                                            .replace("lr: 0.0003", "lr: 0.001"))
    assert main(["train", "--resume", str(tmp_path / "d")]) == 2


def test_checkpoint_config_check_names_the_field_and_tolerates_added_fields(tmp_path):
    from oc_jax.core.config import to_dict

    cfg = Config(**SMALL)
    saved = to_dict(cfg)
    del saved["host_step_timeout"]  # a field added after the checkpoint was written: its default
    checkpoint.check_config({"config": saved}, cfg, tmp_path)
    with pytest.raises(checkpoint.CheckpointError, match=r"field 'lr': 0.001 in the checkpoint"):
        checkpoint.check_config({"config": {**saved, "lr": 1e-3}}, cfg, tmp_path)
    with pytest.raises(checkpoint.CheckpointError, match="cannot read.*unknown config key 'gone'"):
        checkpoint.check_config({"config": {**saved, "gone": 1}}, cfg, tmp_path)


def test_non_finite_loss_stops_with_metric_seed_and_step(tmp_path, monkeypatch):
    real = drivers.make_train

    def poisoned(config):
        tr = real(config)

        def chunk(state, hp):
            state, m = tr.train_chunk(state, hp)
            bad = state.env_steps > 2 * config.horizon * config.chunk_iterations
            m["loss/critic"] = jnp.where(bad, jnp.nan, m["loss/critic"])
            return state, m

        return tr._replace(train_chunk=chunk)

    monkeypatch.setattr(drivers, "make_train", poisoned)
    with pytest.raises(NumericalError,
                       match=r"non-finite loss/critic for seed\(s\) \[0, 1\] .* env step 384.*chunk 2"):
        runner.run(Config(**SMALL), tmp_path / "n", progress=False)
    assert checkpoint.latest(tmp_path / "n") == 2  # the last good checkpoint is kept


def test_sigterm_checkpoints_and_the_run_resumes(tmp_path):
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "oc_jax", "train", "--no-progress", "--out", str(out), "--set",
           *SET, "total_steps=640000"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and not (out / "metrics.jsonl").exists() or \
            (out / "metrics.jsonl").stat().st_size == 0:
        time.sleep(0.5)
        assert p.poll() is None, p.communicate()
    os.kill(p.pid, signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, err
    assert "Resume with: oc-jax train --resume" in err and "Traceback" not in err
    step = checkpoint.latest(out)
    assert step is not None
    rows = len((out / "metrics.jsonl").read_text().splitlines())
    meta = json.loads(next((out / checkpoint.CKPT_DIR / str(step)).rglob("*meta*/*")).read_text()) \
        if list((out / checkpoint.CKPT_DIR / str(step)).rglob("*meta*/*")) else None
    if meta is not None:
        assert meta["metric_rows"] == rows


def test_mjx_env_state_with_zero_size_arrays_round_trips(tmp_path):
    """MJX data holds zero-size arrays (e.g. `act` of the pendulum), which orbax cannot store."""
    from oc_jax.envs import make_env

    env = make_env("inverted_pendulum")
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
    assert any(x.size == 0 for x in jax.tree.leaves(state))
    checkpoint.save(tmp_path, 1, {checkpoint.EXTRAS: state}, {"chunk": 1})
    restored, meta = checkpoint.restore(tmp_path, {checkpoint.EXTRAS: jax.eval_shape(lambda: state)})
    restored = restored[checkpoint.EXTRAS]
    assert meta["chunk"] == 1
    assert jax.tree.structure(restored) == jax.tree.structure(state)
    for x, y in zip(jax.tree.leaves(state), jax.tree.leaves(restored)):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_kill_9_loses_at_most_the_work_since_the_last_checkpoint(tmp_path):
    """SIGKILL mid-run (no handler runs), then --resume: continues from the last complete
    checkpoint (a half-written one is ignored), drops the rows logged after it, and finishes."""
    out = tmp_path / "k"
    n_chunks = 16
    cmd = [sys.executable, "-m", "oc_jax", "train", "--no-progress", "--out", str(out), "--set", *SET,
           f"total_steps={64 * n_chunks}", "checkpoint_every=2"]
    # both processes compile the same program: the second one loads it from jax's persistent cache
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache"),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env)
    deadline = time.time() + 300
    while (checkpoint.latest(out) or 0) < 4:
        assert p.poll() is None and time.time() < deadline, p.communicate()
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    assert p.returncode == -signal.SIGKILL
    last = checkpoint.latest(out)
    assert 4 <= last < n_chunks
    before = (out / "metrics.jsonl").read_text().splitlines()
    assert len(before) >= last  # rows of chunks after the checkpoint (maybe a partial line) too
    r = subprocess.run([sys.executable, "-m", "oc_jax", "train", "--no-progress", "--resume", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [row["env_steps"] for row in rows] == [64 * (i + 1) for i in range(n_chunks)]
    assert (out / "metrics.jsonl").read_text().splitlines()[:last] == before[:last]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from_chunk"] == last and summary["env_steps_per_seed"] == 64 * n_chunks


def test_the_leftover_tasks_of_a_failed_write_report_nothing(caplog):
    """After a failed write the checkpoint library's pending writes fail too, in tasks nobody awaits
    any more; asyncio reports each ("Task exception was never retrieved" and its traceback) when the
    task is collected, which may be at the interpreter's exit, after the one line. From the first
    failed write on (`checkpoint.save` settling it), such reports of tasks failing inside orbax or
    tensorstore are dropped; any other task's report is kept."""
    import asyncio
    import gc

    library = {}
    exec(compile("async def write():\n    raise ValueError('NOT_FOUND: Error writing local file')\n",
                 os.path.join(os.sep, "site-packages", "orbax", "checkpoint", "write.py"), "exec"), library)

    async def ours():
        raise ValueError("a task of oc-jax's own")

    def leave(coro) -> None:  # run the task until it fails, then drop it unawaited
        loop = asyncio.new_event_loop()
        task = loop.create_task(coro)
        loop.run_until_complete(asyncio.sleep(0.01))
        loop.close()
        del task
        gc.collect()

    checkpoint._settle()  # what a failed write does
    with caplog.at_level("ERROR", logger="asyncio"):
        leave(library["write"]())
        leave(ours())
    reports = [r for r in caplog.records if "never retrieved" in r.getMessage()]
    assert len(reports) == 1 and "oc-jax's own" in str(reports[0].exc_info[1]), reports
