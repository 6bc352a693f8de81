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


# ------------------------------------------------- the full-size v5 figures, on a synthetic folder

RUNTIME = {
    "cpu": {"arch": "x86_64", "model": "Test CPU", "cores": 2, "vector": "avx2", "xla_max_isa": "AVX2"},
    "versions": {"jax": "0.0.1", "mujoco": "9.9.9"},
    "accelerator": "cpu",
}


def _write_sweep(folder: Path, spec, done, returns) -> None:
    """A sweep folder as `oc-jax sweep` leaves it: sweep.yaml, and per finished cell its config.yaml
    and summary.json (unfinished cells: config only); `returns(cell)` draws a finished cell's curve."""
    import json

    import yaml

    from oc_jax.core.config import to_dict
    from oc_jax.run.sweep_folder import write_spec
    from oc_jax.run.sweep_spec import cells

    folder.mkdir(parents=True)
    write_spec(spec, folder)
    for c in cells(spec):
        d = folder / "cells" / c.name
        d.mkdir(parents=True)
        (d / "config.yaml").write_text(yaml.safe_dump(to_dict(c.config), sort_keys=False))
        if done(c):
            summary = {
                "env": c.config.env,
                "num_options": c.config.num_options,
                "status": "done",
                "device": "cpu:0",
                "runtime": RUNTIME,
            }
            (d / "summary.json").write_text(json.dumps(summary))
            returns(c)


@pytest.fixture(scope="module")
def v5_root(tmp_path_factory):
    """figures.py's layout at a toy size: Figure 1 (Walker2d-v5, 1/2/4 options x 3 seeds, 20k steps,
    the 4-option seed 2 unfinished) and Figure 2 (our PPO 2 seeds, SB3 2 seeds), with the seeds.csv
    that `figures ... --draw-only` writes from the finished runs."""
    import json

    import numpy as np

    from experiments.paper.figures import spec_path
    from oc_jax.run.sweep_spec import make_spec

    root = tmp_path_factory.mktemp("figures")
    rng = np.random.default_rng(0)
    bins = [5000, 10000, 15000, 20000]
    truth: dict = {}

    def curve(label):
        def f(c):
            y = rng.uniform(-50, 3000, len(bins)).round(1)
            truth.setdefault(label(c), {})[c.seed] = y
            return y

        return f

    f1 = make_spec(spec_path("figure1", "walker2d", False), seeds=3, overrides={"total_steps": 20000})
    _write_sweep(
        root / "figure1" / "walker2d",
        f1,
        lambda c: not (c.config.num_options == 4 and c.seed == 2),
        curve(lambda c: f"{c.config.num_options} option{'s' * (c.config.num_options > 1)}"),
    )
    f2 = make_spec(spec_path("figure2", "walker2d", False, "_ppo"), seeds=2, overrides={"total_steps": 20000})
    _write_sweep(root / "figure2" / "walker2d", f2, lambda c: True, curve(lambda c: "ours: PPO"))
    for seed in (0, 1):
        d = root / "figure2" / "sb3" / "walker2d" / f"seed={seed}"
        d.mkdir(parents=True)
        (d / "summary.json").write_text(
            json.dumps({"status": "done", "env": "gym:Walker2d-v5", "device": "cpu (torch, 1 thread)"})
        )
        truth.setdefault("SB3 PPO", {})[seed] = rng.uniform(0, 2000, len(bins)).round(1)
    for fig in ("figure1", "figure2"):
        with open(root / f"{fig}_seeds.csv", "w") as f:
            f.write("task,curve,seed,env_steps,return\n")
            for label, seeds in truth.items():
                if (fig == "figure1") == ("option" in label):
                    for s, y in sorted(seeds.items(), key=lambda t: -t[0]):  # any order in the file
                        f.writelines(f"walker2d,{label},{s},{b},{v}\n" for b, v in zip(bins, y))
    return root, truth


def _cells(table: str) -> list[list[str]]:
    return [[x.strip() for x in ln.strip("|").split("|")] for ln in table.splitlines()[2:]]


def test_the_v5_figure_tables_read_what_finished(v5_root):
    import numpy as np

    from oc_jax.report import stats
    from oc_jax.run import provenance

    root, truth = v5_root
    rows = _cells(tables.figure1_v5(root))
    assert [r[1] for r in rows] == ["1 option", "2 options", "4 options"]
    for r, label in zip(rows, ["1 option", "2 options", "4 options"]):
        fin = [float(stats.final_returns(truth[label][s][None])[0]) for s in sorted(truth[label])]
        assert r[3].split(" [")[0] == tables.num(float(np.mean(fin)))
        assert r[4].split(" [")[0] == tables.num(float(stats.iqm(np.asarray(fin))))
        assert r[0] == "Walker2d-v5, physics auto"
        assert r[6] == provenance.describe(RUNTIME)
        assert r[7] == "`oc-jax sweep configs/sweeps/figure1_walker2d.yaml --seeds 3 --set total_steps=20000`"
    assert rows[0][2] == "3 × 20k" and rows[2][2] == "2 of 3 (the rest unfinished) × 20k"
    rows = _cells(tables.figure2_v5(root))
    assert [r[1] for r in rows] == ["our PPO", "SB3 PPO"]
    ppo_steps = 18432  # total_steps=20000 rounded down to whole updates of 2048, as the folder recorded
    assert (
        rows[0][7]
        == f"`oc-jax sweep configs/sweeps/figure2_ppo_walker2d.yaml --seeds 2 --set total_steps={ppo_steps}`"
    )
    assert rows[1][0] == "gym:Walker2d-v5" and rows[1][6] == "cpu (torch, 1 thread)"
    readme = _cells(tables.readme_results(root))
    assert len(readme) == 5 and readme[0][1] == "Option-Critic + PPO, 1 option"


def test_the_v5_figure_tables_of_an_empty_folder_are_their_headers(tmp_path):
    for fn in (tables.figure1_v5, tables.figure2_v5, tables.readme_results):
        assert len(fn(tmp_path).splitlines()) == 2


def test_the_isa_table_compares_hashes_between_settings_and_machines(tmp_path):
    import json

    def row(model, isa, sha, t, jax="0.10.2", cores=2):
        rt = {**RUNTIME, "cpu": {**RUNTIME["cpu"], "model": model, "cores": cores, "xla_max_isa": isa},
              "versions": {**RUNTIME["versions"], "jax": jax}}
        return {
            "run": "default",
            "isa": isa,
            "cmd": "oc-jax train",
            "train_seconds": t,
            "metrics_sha256": sha,
            "runtime": rt,
        }

    rows = [
        row("A", "AVX2", "x", 10.0),
        row("A", "native", "y", 12.0),
        row("A", "native", "y", 14.0),
        row("A", "AVX2", "x", 11.0),
        row("B", "AVX2", "x", 20.0),
        row("B", "native", "x", 20.0),
    ]

    def write(name, rs):
        (tmp_path / name).write_text("".join(json.dumps(r) + "\n" for r in rs))

    write("a.jsonl", rows[:4])
    write("b.jsonl", rows[4:])
    a, b = _cells(tables.isa_table(tmp_path))
    assert a[0].startswith("A (2 cores, avx2)") and "XLA ISA" not in a[0]
    assert a[3:] == ["10.50", "13.00", "1.238", "differ", "bit-identical on 2", "differ (2 hashes on 2)"]
    assert b[3:] == ["20.00", "20.00", "1.000", "bit-identical", "bit-identical on 2",
                     "differ (2 hashes on 2)"]
    rows[4]["metrics_sha256"] = "z"
    write("b.jsonl", rows[4:])
    assert _cells(tables.isa_table(tmp_path))[0][7] == "differ (2 hashes on 2)"
    # another jax version is another comparison, and one setting alone is a row of its own
    write("c.jsonl", [row("C", "AVX2", "w", 5.0, jax="0.11.2"),
                      row("C", "AVX2", "w", 5.0, jax="0.11.2", cores=16)])
    c = _cells(tables.isa_table(tmp_path))[2]
    assert c[0].startswith("C (2 cores") and c[3:] == ["5.00", "—", "—", "one setting run",
                                                        "bit-identical on 2", "—"]


# ------------------------------------------------- the full-size comparison: follow-up agents


def test_a_follow_up_is_a_row_only_once_its_sweep_is_whole_and_leaves_the_targets(tmp_path, monkeypatch):
    """compare_v5_full reads <Task>/{ppo,oc} and, where committed whole, a follow-up's folder: a copy
    of the option agent's cells as the follow-up gives the option agent's numbers under the follow-up's
    label, a follow-up missing one cell's summary gives no row, and the targets' summary counts the
    selected agent only."""
    import shutil

    src = tables.COMPARE / "HalfCheetah-v5"
    root = tmp_path / "compare"
    for sub in ("ppo", "oc"):
        shutil.copytree(src / sub, root / "HalfCheetah-v5" / sub)
    monkeypatch.setattr(tables, "COMPARE", root)
    monkeypatch.setattr(tables, "COMPARE_TASKS", ("HalfCheetah-v5",))

    def rows():
        tables.compare_results.cache_clear()
        return _cells(tables.compare_v5_full()), tables.compare_v5_full_summary()

    base, summary = rows()
    assert [r[1] for r in base] == list(tables.COMPARE_AGENTS)
    (label, sub), = tables.COMPARE_FOLLOW_UPS.items()
    shutil.copytree(root / "HalfCheetah-v5" / "oc", root / "HalfCheetah-v5" / sub)
    cut = sorted((root / "HalfCheetah-v5" / sub / "cells").glob("*"))[3] / "summary.json"
    kept = cut.read_bytes()
    cut.unlink()
    assert rows() == (base, summary)  # unfinished: no row
    cut.write_bytes(kept)
    grown, grown_summary = rows()
    assert grown[:2] == base and grown[2][1] == label and grown[2][2:] == base[1][2:]
    assert grown_summary == summary
    tables.compare_results.cache_clear()
