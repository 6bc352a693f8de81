"""The generated results tables of README.md and docs/ against the committed data, byte for byte.

`experiments/paper/tables.py` writes every table between `<!-- table:NAME -->` markers from the
per-seed data under experiments/results/. Here the docs are regenerated in memory and compared with
the committed text: any hand edit of a generated table, or a data file changed without rerunning
`python -m experiments.paper.tables`, fails. The check itself is tested: one digit changed in any
generated table (every table, a digit drawn by hypothesis) is reported. A cross-check reads the same
per-seed data through another writer: figures.py's own summaries (`figureK_final.csv`, 2000
resamples) agree with the generated means to the printed digit.
"""

import csv
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments.paper import tables

REPO = Path(__file__).resolve().parents[1]


def _regions(doc: str) -> list[tuple[str, int, int]]:
    """(name, start, end) of each generated region's body in a doc."""
    text = (REPO / doc).read_text()
    return [(m.group(2), m.start(3), m.end(3)) for m in tables.REGION.finditer(text)]


def test_every_generated_table_matches_the_committed_data_byte_for_byte():
    diffs = tables.stale(REPO)
    assert not diffs, (
        "generated tables differ from the docs (run `python -m experiments.paper.tables`):\n"
        + "\n".join("\n".join(d[:40]) for d in diffs.values())
    )


def test_the_docs_hold_every_table_once():
    names = [n for doc in tables.DOCS if (REPO / doc).is_file() for n, _, _ in _regions(doc)]
    assert sorted(names) == sorted(tables.TABLES), "each table in TABLES appears in exactly one doc"


def test_an_unknown_table_name_is_an_error():
    with pytest.raises(KeyError, match="unknown table 'nope'"):
        tables.render("<!-- table:nope -->\nx\n<!-- /table:nope -->\n")


REGIONS = [(doc, name, a, b) for doc in tables.DOCS if (REPO / doc).is_file() for name, a, b in _regions(doc)]


@pytest.mark.parametrize("doc,name,a,b", REGIONS, ids=[r[1] for r in REGIONS])
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_one_digit_changed_by_hand_fails_the_check(doc, name, a, b, data):
    text = (REPO / doc).read_text()
    digits = [a + m.start() for m in re.finditer(r"\d", text[a:b])]
    assert digits, f"{name}: a generated table with no digit"
    i = data.draw(st.sampled_from(digits))
    new = str((int(text[i]) + data.draw(st.integers(1, 9))) % 10)
    edited = text[:i] + new + text[i + 1 :]
    assert tables.render(edited)[0] != edited, f"{doc}: a changed digit in {name} went unnoticed"
    assert tables.render(edited)[0] == text


def test_stale_names_the_doc_with_the_edited_table(tmp_path):
    for doc in tables.DOCS:
        (tmp_path / doc).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / doc).write_text((REPO / doc).read_text())
    doc, name, a, b = next(r for r in REGIONS if r[1] == "readme_v5")
    text = (tmp_path / doc).read_text()
    i = a + re.search(r"\d", text[a:b]).start()
    (tmp_path / doc).write_text(text[:i] + str((int(text[i]) + 1) % 10) + text[i + 1 :])
    assert list(tables.stale(tmp_path)) == [doc]


@pytest.mark.parametrize(
    "folder,fig",
    [("figures_brax_ports", "figure1"), ("figures_brax_ports", "figure2"), ("figures_small", "figure1")],
)
def test_the_generated_means_agree_with_the_figure_scripts_summaries(folder, fig):
    """figures.py summarised the same per-seed data when it drew the figure (figureK_final.csv)."""
    path = tables.RES / folder / f"{fig}_seeds.csv"
    with open(tables.RES / folder / f"{fig}_final.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows
    for r in rows:
        fin = tables.finals_of(path, r["task"], r["curve"])
        assert len(fin) == int(r["n"])
        for stat in ("mean", "iqm"):
            assert abs(tables.point(fin, stat) - float(r[stat])) <= 0.05 * max(
                1.0, abs(float(r[stat])) / 100
            ), (r["task"], r["curve"], stat)


def test_seeds_sort_numerically():
    assert sorted(["10", "2", "1"], key=tables.seed_key) == ["1", "2", "10"]
    assert sorted(["run/10", "run/9"], key=tables.seed_key) == ["run/9", "run/10"]


def test_a_printed_ci_end_keeps_only_the_digits_its_draws_agree_on():
    import numpy as np

    assert tables.stable_end(np.array([968.71, 968.69, 968.74]), 1) == "968.7"
    assert tables.stable_end(np.array([968.2, 969.4, 968.9]), 1) == "970"  # spread 1.2 > 1: tens
    assert tables.stable_end(np.array([-14.81, -14.79]), 1) == "\u221214.8"
