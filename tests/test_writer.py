"""The run folder's writer (oc_jax/run/writer.py) on a claimed tmp folder, with no driver and no
compile: rows appended, the rewrite on resume, the resume's checks of metrics.jsonl, the folder
identity guard, the summary, and every file recorded in the folder's manifest."""

import json
import os

import numpy as np
import pytest

from oc_jax.run import checkpoint, folders
from oc_jax.run.writer import RunWriter

SEEDS = [0, 1]


def metrics(k: int) -> dict[str, np.ndarray]:
    """Loop step k of two elements, one update each: env step 8 k, return k + element."""
    return {"env_steps": np.full((2, 1), 8 * k), "episode_return": np.array([[k], [k + 1.0]]),
            "loss/critic": np.zeros((2, 1))}


def rows(out) -> list[tuple[int, int]]:
    return [(r["seed"], r["env_steps"]) for r in map(json.loads, (out / "metrics.jsonl").read_text()
                                                     .splitlines())]


@pytest.fixture
def out(tmp_path):
    claim = folders.claim_folder(tmp_path / "run")
    yield claim.path
    claim.release()


def write(out, ks, final: bool = True, **kw) -> RunWriter:
    w = RunWriter(out, SEEDS, **kw)
    for k in ks:
        w.append(k, metrics(k), 8 * k)
    w.close(final=final, last_line="done")
    return w


def test_rows_are_appended_seed_major_logged_and_recorded(out):
    w = write(out, [1, 2])
    assert rows(out) == [(0, 8), (1, 8), (0, 16), (1, 16)] and w.rows == 4
    log = (out / "logs" / "process_0.log").read_text().splitlines()
    assert [line.split(" ", 2)[2] for line in log] == ["chunk 1: env step 8 per seed",
                                                       "chunk 2: env step 16 per seed", "done"]
    assert folders.owns_file(out / "metrics.jsonl") and folders.owns_file(out / "logs" / "process_0.log")
    assert folders.read_manifest(out)["metrics.jsonl"].get("o") is None  # closed as finished
    assert w.read_rows()[-1] == {"seed": 1, "env_steps": 16, "episode_return": 3.0, "loss/critic": 0.0}


def test_an_interrupted_file_stays_open_and_a_resume_drops_the_rows_past_the_checkpoint(out):
    write(out, [1, 2, 3], final=False)
    assert folders.read_manifest(out)["metrics.jsonl"]["o"] == 1  # a resume appends to it
    meta = {"chunk": 2, "env_steps": 16, "metric_rows": 4}
    w = write(out, [3, 4], resume=True, meta=meta)
    assert rows(out) == [(0, 8 * k) if i % 2 == 0 else (1, 8 * k)
                         for k in (1, 2, 3, 4) for i in (0, 1)]
    assert w.rows == 8 and folders.owns_file(out / "metrics.jsonl")
    assert len((out / "logs" / "process_0.log").read_text().splitlines()) == 4 + 3  # appended


@pytest.mark.parametrize("damage, match", [
    (lambda lines: lines[:3], "holds 3 rows but checkpoint 2 .* was written after 4"),
    (lambda lines: [lines[0], lines[1], lines[0], lines[3]], "line 3: seed 0 at env step 8 after line 1"),
    (lambda lines: lines[:2] + ['{"seed": 1'] + lines[3:], "line 3 is not a metrics row"),
    (lambda lines: [ln.replace('"seed": 1', '"seed": 7') for ln in lines], r"seed\(s\) \[7\]"),
])
def test_a_resume_refuses_a_metrics_file_that_disagrees_with_the_checkpoint(out, damage, match):
    write(out, [1, 2], final=False)
    lines = (out / "metrics.jsonl").read_text().splitlines()
    folders.write_text(out / "metrics.jsonl", "".join(x + "\n" for x in damage(lines)))
    before = (out / "metrics.jsonl").read_bytes()
    with pytest.raises(checkpoint.CheckpointError, match=match):
        RunWriter(out, SEEDS, resume=True, meta={"chunk": 2, "env_steps": 16, "metric_rows": 4})
    assert (out / "metrics.jsonl").read_bytes() == before  # refused before anything is written


def test_a_resume_refuses_rows_past_the_checkpoint_env_steps(out):
    write(out, [1, 2], final=False)
    with pytest.raises(checkpoint.CheckpointError, match="rows past env step 8"):
        RunWriter(out, SEEDS, resume=True, meta={"chunk": 1, "env_steps": 8, "metric_rows": 4})


def _replace_folder(out):
    os.rename(out, out.with_name("moved"))
    out.mkdir()
    folders.write_marker(out, "run")


def _new_marker(out):
    (out / folders.MARKER).unlink()
    folders.write_marker(out, "run")


@pytest.mark.parametrize("change", [_replace_folder, _new_marker], ids=["replaced", "new-marker"])
def test_the_guard_stops_a_run_whose_folder_changed_under_it(out, change):
    lost = []
    w = RunWriter(out, SEEDS, on_lost=lambda: lost.append(True))
    w.append(1, metrics(1), 8)
    w.check(1)
    change(out)
    with pytest.raises(folders.RunDirError, match="was deleted, replaced or made unwritable during "
                                                  "the run; stopped after chunk 2") as e:
        w.append(2, metrics(2), 16)
    assert "\n" not in str(e.value) and lost == [True]
    w.close(final=False)
    written = out if change is _new_marker else out.with_name("moved")
    assert rows(written) == [(0, 8), (1, 8)]  # nothing more written
    assert change is _new_marker or not (out / "metrics.jsonl").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_the_guard_stops_a_run_whose_folder_became_unwritable(out):
    w = RunWriter(out, SEEDS, unit="update")
    os.chmod(out, 0o500)
    try:
        with pytest.raises(folders.RunDirError, match="stopped after update 3"):
            w.check(3)
    finally:
        os.chmod(out, 0o700)
        w.close()


def test_a_process_other_than_0_writes_its_log_only(out):
    w = write(out, [1, 2], main=False)
    _replace_folder(out)  # not checked either: the folder is process 0's
    w.check(3)
    assert not (out.with_name("moved") / "metrics.jsonl").exists() and w.rows == 4
    assert (out.with_name("moved") / "logs" / "process_0.log").is_file()


def test_the_summary_is_written_whole_without_out_dir_and_recorded(out):
    w = write(out, [1])
    w.write_summary({"env": "probe_counter", "final_return": {0: 1.0, 1: None}, "out_dir": str(out)})
    assert json.loads((out / "summary.json").read_text()) == {
        "env": "probe_counter", "final_return": {"0": 1.0, "1": None}}
    assert folders.owns_file(out / "summary.json")


def test_tensorboard_files_are_recorded_as_the_writer_closes(out):
    pytest.importorskip("tensorboardX")
    write(out, [1, 2], tensorboard=True)
    events = list((out / "tb").iterdir())
    assert events and all(folders.owns_file(p) for p in events)
    assert folders.read_manifest(out)["tb"].get("o") is None  # closed
