"""Per-file ownership (oc_jax/run/folders.py): every folder oc-jax writes keeps a manifest of the
files it wrote (size, sha256); `--overwrite`, eval, plot, sweep resume and resume delete or replace
only files in it that are unchanged; anything else is exit 2 and one line naming the first such
file, with nothing changed. Paths reach the checkpoint library in a form it cannot misread.

Generated cases: a tree of oc-jax files with foreign changes (added files, edits, empty folders,
links) against `first_foreign` / `remove_owned`; odd folder names against a checkpoint's write,
listing, read and manifest."""

from __future__ import annotations

import json
import os
import shutil
import string
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_loop import CFG, CountingDriver
from test_shell_contract import TINY, one_line_exit_2, snapshot, stand_in_run

from oc_jax.cli import main
from oc_jax.core.config import parse_overrides
from oc_jax.run import checkpoint, folders, loop
from oc_jax.run.sweep_folder import start_cell, write_spec
from oc_jax.run.sweep_spec import cells, make_spec


def _foreign(p: Path, text: str = "mine\n") -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


# --- the promised results, one per defect -----------------------------------------------------------
@pytest.mark.parametrize("where", ["NOTES.txt", "plots/mine.png", "checkpoints/2/extra"])
@pytest.mark.parametrize("command", ["train", "sweep"])
def test_overwrite_refuses_a_run_folder_holding_a_user_file_and_changes_nothing(command, where, tmp_path,
                                                                                capsys):
    run = stand_in_run(tmp_path / "run")
    folders.open_folder(run / "plots", "plots", "plots folder").release()
    folders.write_text(run / "plots" / "timeline.png", "a figure")
    _foreign(run / where)
    before = snapshot(tmp_path)
    line = one_line_exit_2([command, "--out", str(run), "--overwrite", "--no-progress", "--set", *TINY],
                           capsys, where.split("/")[-1])
    assert "not written by oc-jax" in line
    assert snapshot(tmp_path) == before


def test_overwrite_refuses_a_file_changed_since_oc_jax_wrote_it(tmp_path, capsys):
    run = stand_in_run(tmp_path / "run")
    with open(run / "config.yaml", "a") as f:
        f.write("# my note\n")
    before = snapshot(tmp_path)
    one_line_exit_2(["train", "--out", str(run), "--overwrite", "--no-progress", "--set", *TINY], capsys,
                    "config.yaml' is changed since oc-jax wrote it")
    assert snapshot(tmp_path) == before


def test_eval_overwrite_refuses_an_evaluation_holding_a_user_file(tmp_path, capsys):
    run = stand_in_run(tmp_path / "run")
    ev = run / "eval"
    with folders.staged_folder(ev, "eval", overwrite=False) as tmp:
        folders.write_text(tmp / "eval.json", '{"episodes": 1}')
    _foreign(ev / "NOTES.md")
    before = snapshot(tmp_path)
    one_line_exit_2(["eval", str(run), "--overwrite"], capsys, "NOTES.md' is not written by oc-jax")
    assert snapshot(tmp_path) == before


def test_plot_overwrite_refuses_a_user_file_inside_a_marked_folder(tmp_path, capsys):
    run = stand_in_run(tmp_path / "run")
    mine = _foreign(run / "curves.png", "my own text, no tag\n")
    before = snapshot(tmp_path)
    one_line_exit_2(["plot", str(run), "--out", str(mine), "--overwrite"], capsys, "not written by oc-jax")
    assert snapshot(tmp_path) == before
    mine.unlink()  # a figure oc-jax wrote there is replaced
    assert main(["plot", str(run), "--out", str(mine)]) == 0
    assert folders.owns_file(mine)


def _sweep_with_a_cut_off_cell(tmp_path: Path) -> tuple[Path, Path]:
    spec = make_spec(None, None, parse_overrides(TINY), [1], 1, {})
    out = tmp_path / "sw"
    out.mkdir()
    folders.write_marker(out, "sweep")
    folders.FolderLock(out, "sweep folder").release()  # the lock file a sweep leaves
    write_spec(spec, out)
    d = start_cell(out, cells(spec)[0])  # cut off: no summary.json
    folders.write_text(d / "metrics.jsonl", "")
    folders.FolderLock(d).release()
    return out, d


def test_sweep_resume_refuses_to_rerun_a_cell_holding_a_user_file(tmp_path, capsys):
    out, cell = _sweep_with_a_cut_off_cell(tmp_path)
    _foreign(cell / "analysis.txt")
    before = snapshot(tmp_path)
    one_line_exit_2(["sweep", "--resume", str(out), "--no-progress"], capsys,
                    "analysis.txt' is not written by oc-jax")
    assert snapshot(tmp_path) == before


def test_resume_refuses_a_metrics_file_with_a_duplicated_row(tmp_path, capsys):
    """A row replaced by a copy of the next one: the manifest's hash differs (exit 2); and in a
    folder from before manifests the rows' steps do (`check_metrics`)."""
    for marked in (True, False):
        run = stand_in_run(tmp_path / f"run{marked}", marked=marked)
        lines = (run / "metrics.jsonl").read_text().splitlines(keepends=True)
        lines[0] = lines[2]  # seed 0's first row replaced by its second
        (run / "metrics.jsonl").write_text("".join(lines))
        before = snapshot(tmp_path)
        one_line_exit_2(["train", "--resume", str(run), "--no-progress"], capsys,
                        "changed since oc-jax wrote it" if marked else "duplicated, reordered or lost")
        assert snapshot(tmp_path) == before


@given(st.lists(st.integers(1, 4), min_size=1, max_size=6), st.integers(0, 10), st.data())
@settings(max_examples=60, deadline=None)
def test_check_metrics_refuses_any_repeated_or_backward_step(steps, seed_shift, data):
    """Rows of one seed whose env steps do not strictly increase are refused, whatever they are."""
    seeds = [seed_shift]
    rows, t = [], 0
    for dt in steps:
        t += dt
        rows.append(t)
    i = data.draw(st.integers(0, len(rows) - 1))
    j = data.draw(st.integers(0, len(rows) - 1))
    broken = list(rows)
    broken[i] = rows[j]
    bad = any(b <= a for a, b in zip(broken, broken[1:]))
    d = Path(f"/tmp/i36a-check-metrics-{os.getpid()}")
    d.mkdir(exist_ok=True)
    (d / "metrics.jsonl").write_text("".join(json.dumps({"seed": seed_shift, "env_steps": s}) + "\n"
                                             for s in broken))
    meta = {"metric_rows": len(broken), "env_steps": max(broken), "chunk": 1}
    if bad:
        with pytest.raises(checkpoint.CheckpointError, match="duplicated, reordered or lost"):
            checkpoint.check_metrics(d, meta, seeds)
    else:
        checkpoint.check_metrics(d, meta, seeds)
    shutil.rmtree(d)


def test_overwrite_of_the_current_folder_is_one_line(tmp_path, capsys, monkeypatch):
    run = stand_in_run(tmp_path / "run")
    monkeypatch.chdir(run)
    before = snapshot(tmp_path)
    for out in (".", "..", str(run)):
        one_line_exit_2(["train", "--out", out, "--overwrite", "--no-progress", "--set", *TINY], capsys,
                        "current folder")
    assert snapshot(tmp_path) == before


# --- a run folder that moves or goes while a checkpoint is written -----------------------------------
def _during_checkpoint(monkeypatch, action):
    """Run `action(run_dir)` at the start of the next checkpoint write (after the loop's checks)."""
    real = folders.record_open_folder
    fired = []

    def hooked(path, root=None, closed=False):
        if not closed and not fired:
            fired.append(1)
            action(Path(path).parent)  # the run folder of its checkpoints/ folder
        return real(path, root=root, closed=closed)

    monkeypatch.setattr(checkpoint.folders, "record_open_folder", hooked)


@pytest.mark.parametrize("how", ["rename", "delete"])
def test_a_folder_renamed_or_deleted_while_a_checkpoint_is_written_is_one_line(how, tmp_path, monkeypatch):
    out, moved = tmp_path / "r", tmp_path / "moved"
    _during_checkpoint(monkeypatch, (lambda d: d.rename(moved)) if how == "rename" else shutil.rmtree)
    with pytest.raises(folders.RunDirError, match="was deleted, replaced or made unwritable") as e:
        loop.train(CountingDriver(), out, progress=False)
    assert "\n" not in str(e.value)
    assert not out.exists()  # nothing recreated at the old path
    assert sorted(os.listdir(tmp_path)) == (["moved"] if how == "rename" else [])


def test_a_run_whose_marker_goes_mid_run_stops(tmp_path):
    """`rm -rf` racing a write can leave the folder but not its marker: the run stops, one line."""
    out = tmp_path / "r"

    def unmark(k):
        if k == 2:
            (out / folders.MARKER).unlink()

    with pytest.raises(folders.RunDirError, match="was deleted, replaced or made unwritable"):
        loop.train(CountingDriver(on_chunk=unmark), out, progress=False)
    assert checkpoint.latest(out) is None or checkpoint.latest(out) <= 2


def test_library_path_follows_a_renamed_folder(tmp_path):
    d, moved = tmp_path / "a[b]", tmp_path / "moved"
    d.mkdir()
    with folders.library_path(d) as base:
        assert not any(c in str(base) for c in "[]*?\\")
        d.rename(moved)
        (base / "x").write_text("1")
    assert (moved / "x").read_text() == "1" and not d.exists()


# --- generated trees: what is foreign, what is removed --------------------------------------------
_NAMES = st.text(string.ascii_lowercase + "_.", min_size=1, max_size=6).filter(
    lambda n: n not in (".", "..") and not n.startswith(".oc-jax"))


@given(ours=st.lists(st.tuples(st.lists(_NAMES, min_size=1, max_size=3), st.binary(max_size=40)),
                     min_size=1, max_size=6),
       changes=st.lists(st.tuples(st.sampled_from(["add", "edit", "grow", "empty_dir", "link"]),
                                  st.integers(0, 50), _NAMES), max_size=3))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_first_foreign_and_remove_owned_on_generated_trees(tmp_path, ours, changes):
    root = tmp_path / "case"
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir()
    folders.write_marker(root, "run")
    written: dict[Path, bytes] = {}
    for parts, data in ours:
        p = root.joinpath(*parts)
        if any(q in written for q in [p, *p.parents]) or any(p in w.parents for w in written):
            continue  # a name already used as a file or a folder
        p.parent.mkdir(parents=True, exist_ok=True)
        folders.write_bytes(p, data)
        written[p] = data
    assert folders.first_foreign(root) is None
    files = sorted(written)
    foreign: set[Path] = set()
    for what, i, name in changes:
        target = files[i % len(files)]
        if what == "add" and not (target.parent / (name + "_x")).exists():
            foreign.add(_foreign(target.parent / (name + "_x")))
        elif what == "edit" and target not in foreign:
            target.write_bytes(written[target] + b"!")
            foreign.add(target)
        elif what == "grow":  # appended to after oc-jax closed it: changed too
            with open(target, "ab") as f:
                f.write(b"more")
            foreign.add(target)
        elif what == "empty_dir" and not (target.parent / (name + "_d")).exists():
            (target.parent / (name + "_d")).mkdir()
            foreign.add(target.parent / (name + "_d"))
        elif what == "link" and not (target.parent / (name + "_l")).exists():
            (target.parent / (name + "_l")).symlink_to(target)
            foreign.add(target.parent / (name + "_l"))
    found = folders.first_foreign(root)
    assert (found is None) == (not foreign), (found, foreign)
    if found is not None:
        assert found[0] in foreign
    kept_bytes = {p: (os.readlink(p) if p.is_symlink() else None if p.is_dir() else p.read_bytes())
                  for p in foreign}
    left = folders.remove_owned(root)
    assert (left is None) == (not foreign)
    for p, b in kept_bytes.items():  # everything not oc-jax's is still there, byte for byte
        assert (os.readlink(p) if p.is_symlink() else None if p.is_dir() else p.read_bytes()) == b
    for p in written:
        assert p in foreign or not p.exists()


def test_an_appended_file_is_ours_up_to_its_last_mark_after_a_crash(tmp_path):
    root = tmp_path / "r"
    root.mkdir()
    folders.write_marker(root, "run")
    f = folders.TrackedFile(root / "metrics.jsonl")
    f.write("row 1\n")
    f.mark()
    f.write("row 2, after the checkpoint\n")
    f.flush()  # ... and the process dies: no close
    assert folders.file_status(root / "metrics.jsonl") is None
    assert folders.first_foreign(root) is None
    (root / "metrics.jsonl").write_text("row X\nrow 2, after the checkpoint\n")  # a marked row edited
    assert folders.file_status(root / "metrics.jsonl") == "changed since oc-jax wrote it"


# --- odd names: every library takes them ------------------------------------------------------------
ODD = ["x\\y", "br[a]ck", "st*r?", "a b#%$:{}~,=", "a\\\\b[!x]"]  # more: generated below


def _check_round_trip(d: Path) -> None:
    folders.claim_folder(d).release()
    checkpoint.save(d, 1, {"a": np.arange(4.0)}, {"chunk": 1, "env_steps": 8, "metric_rows": 0})
    checkpoint.save(d, 2, {"a": np.arange(4.0) + 1}, {"chunk": 2, "env_steps": 16, "metric_rows": 0})
    assert checkpoint.latest(d) == 2 and checkpoint.verify(d)["chunk"] == 2
    state, _ = checkpoint.restore(d, {"a": jax.ShapeDtypeStruct((4,), np.float64)})
    assert np.array_equal(state["a"], np.arange(4.0) + 1)
    assert folders.first_foreign(d) is None  # the checkpoints are in its manifest
    assert not list(d.parent.rglob("*orbax-checkpoint-tmp*"))


@pytest.mark.parametrize("name", ODD)
def test_a_checkpoint_under_an_odd_name_is_written_listed_and_read(name, tmp_path):
    _check_round_trip(tmp_path / name / "run")
    assert sorted(os.listdir(tmp_path)) == [name]  # nothing at a sibling path


@given(st.text(st.characters(blacklist_categories=("Cs", "Cc"), blacklist_characters="/\x00"),
               min_size=1, max_size=12).filter(lambda n: n not in (".", "..") and len(n.encode()) < 200))
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_generated_odd_names_round_trip_a_checkpoint(tmp_path, name):
    d = tmp_path / "n" / name
    shutil.rmtree(tmp_path / "n", ignore_errors=True)
    _check_round_trip(d)
    assert os.listdir(tmp_path / "n") == [name]


def test_train_and_resume_under_odd_names(tmp_path, capsys):
    """One folder name holding every odd character at once: trained, stopped, resumed, evaluated."""
    out = tmp_path / "x\\y br[a]ck*?{}" / "run"
    cfg = CFG.replace(total_steps=CFG.horizon * 4)
    s = loop.train(CountingDriver(cfg), out, progress=False, stop_after=2)
    assert s["interrupted"] == 0 and checkpoint.latest(out) == 2
    s = loop.train(CountingDriver(cfg), out, progress=False, resume=True)
    assert "interrupted" not in s and checkpoint.latest(out) == 4
    assert folders.first_foreign(out) is None
    assert sorted(os.listdir(tmp_path)) == ["x\\y br[a]ck*?{}"]


# --- the experiments scripts follow the same rules -------------------------------------------------
def test_figures_draw_only_refuses_a_user_figure_and_redraws_its_own(tmp_path):
    from experiments.paper import figures as figs

    assert figs.main(["figure2", "--draw-only", "--out", str(tmp_path)]) == 0  # writes, recorded
    assert folders.file_status(tmp_path / "figure2.png") is None
    mine = tmp_path / "figure2_final.csv"
    mine.write_text("my own table\n")
    before = snapshot(tmp_path)
    with pytest.raises(folders.ForeignFileError, match="figure2_final.csv' is changed since oc-jax wrote it"):
        figs.main(["figure2", "--draw-only", "--out", str(tmp_path)])
    assert snapshot(tmp_path) == before  # checked before the first file is written


def test_option_search_select_and_diagnose_refuse_user_files_and_folders_without_sweeps(tmp_path, capsys):
    from experiments.studies import option_search as search

    plain = tmp_path / "plain"
    plain.mkdir()
    _foreign(plain / "search.md")
    before = snapshot(tmp_path)
    assert search.main(["select", str(plain)]) == 2  # no sweep folder in it: nothing written
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no sweep folder" in err[0]
    _foreign(tmp_path / "OUT.md", "my notes\n")
    before = snapshot(tmp_path)
    assert search.main(["diagnose", str(plain), "--out", str(tmp_path / "OUT")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "OUT.md' is not written by oc-jax" in err[0]
    assert snapshot(tmp_path) == before


def test_adopt_records_a_folder_from_before_manifests(tmp_path):
    old = tmp_path / "results"
    _foreign(old / "figure1.png", "written by an older oc-jax")
    _foreign(old / "sub" / "table.csv", "a,b\n")
    assert folders.file_status(old / "figure1.png") is not None  # not provably oc-jax's
    assert folders.adopt(old) == 2
    assert folders.first_foreign(old) is None and folders.file_status(old / "sub" / "table.csv") is None
    folders.write_text(old / "figure1.png", "redrawn")  # now replaceable


@pytest.mark.slow
@pytest.mark.parametrize("name", ODD)
def test_the_cli_trains_resumes_and_evaluates_under_an_odd_name(name, tmp_path, capsys):
    """`oc-jax train`, a `--resume` of the stopped run and `eval`, each under an odd --out."""
    out = tmp_path / name
    small = [*TINY, "total_steps=256", "checkpoint_every=1"]
    assert main(["train", "--out", str(out), "--no-progress", "--set", *small]) == 0
    shutil.rmtree(out / checkpoint.CKPT_DIR / "4")  # as if stopped after chunk 3
    (out / "summary.json").unlink()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert checkpoint.latest(out) == 4
    assert main(["eval", str(out), "--episodes", "2"]) == 0
    assert folders.first_foreign(out) is None and sorted(os.listdir(tmp_path)) == [name]
