"""Every committed results folder is oc-jax's own by its manifests, and the command that records
one (`python -m experiments.paper.results_adopt`) adopts only what git holds as committed.

A results folder whose files are not all in its manifests (`.oc-jax.files`: size and sha256 of
each) is one an experiments script refuses to write again (a file that is not oc-jax's is never
replaced), so a folder committed without one, or with a file added or edited by hand since, fails
here; `python -m experiments.paper.results_adopt` records it once its files are committed.
"""

import subprocess
from pathlib import Path

import pytest

from experiments.paper import results_adopt
from oc_jax.run import folders

REPO = Path(__file__).resolve().parents[1]


def test_every_results_folder_has_a_manifest_that_matches_its_files():
    found = results_adopt.data_folders()
    assert len(found) >= 40, found
    bad = {d.name: results_adopt.unowned(d) for d in found}
    bad = {k: v for k, v in bad.items() if v is not None}
    assert not bad, ("results folders whose files are not all in their manifests (commit them, then "
                     "run `python -m experiments.paper.results_adopt`):\n"
                     + "\n".join(f"{k}: {v[0]} {v[1]}" for k, v in sorted(bad.items())))


def _git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path):
    """A git checkout with a committed results folder `results/a` (a file, a subfolder)."""
    r = tmp_path / "repo"
    (r / "results" / "a" / "sub").mkdir(parents=True)
    (r / "results" / "a" / "table.md").write_text("| x |\n")
    (r / "results" / "a" / "sub" / "rows.jsonl").write_text('{"x": 1}\n')
    _git(r, "init", "-q")
    _git(r, "add", ".")
    _git(r, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "data")
    return r


def test_a_committed_folder_is_adopted_and_then_owned(repo):
    a = repo / "results" / "a"
    assert results_adopt.needs_adopting(repo / "results") == [a]
    done = results_adopt.adopt_committed([a], repo)
    assert done == [(a, 2)]
    assert results_adopt.needs_adopting(repo / "results") == []
    assert folders.owns_file(a / "sub" / "rows.jsonl") and folders.folder_kind(a) == "results"


@pytest.mark.parametrize("change", ["untracked", "modified", "staged", "ignored"])
def test_a_folder_holding_anything_not_committed_is_refused_and_nothing_is_written(repo, change):
    a = repo / "results" / "a"
    b = repo / "results" / "b"  # committed too: all or nothing, so it is not adopted either
    b.mkdir()
    (b / "x.json").write_text("{}\n")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "b")
    if change == "untracked":
        (a / "mine.txt").write_text("not committed\n")
    elif change == "modified":
        (a / "table.md").write_text("| y |\n")
    elif change == "staged":
        (a / "table.md").write_text("| y |\n")
        _git(repo, "add", ".")
    else:
        (repo / ".gitignore").write_text("*.log\n")
        (a / "run.log").write_text("ignored\n")
    before = sorted(p.relative_to(repo).as_posix() for p in (repo / "results").rglob("*"))
    with pytest.raises(SystemExit) as e:
        results_adopt.adopt_committed([b, a], repo)
    assert "'results/a/" in str(e.value).replace(str(repo) + "/", "") and "nothing adopted" in str(e.value)
    assert sorted(p.relative_to(repo).as_posix() for p in (repo / "results").rglob("*")) == before
