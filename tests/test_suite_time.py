"""experiments/paper/suite_time.py: the README's suite time from a log of pytest and /usr/bin/time."""

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from experiments.paper import suite_time

N = st.integers(0, 5000)


@given(passed=N, failed=N, skipped=N, wall=st.floats(0, 1e5), user=st.floats(0, 1e5))
def test_parse_reads_the_counts_and_the_times(passed, failed, skipped, wall, user):
    parts = [f"{passed} passed"] + ([f"{failed} failed"] if failed else []) + (
        [f"{skipped} skipped"] if skipped else [])
    log = (f"....\n{', '.join(parts)}, 3 warnings in 12.5s (0:00:12)\n"
           f"{wall:.2f} s wall {user:.2f} user\n")
    got = suite_time.parse(log)
    assert (got["passed"], got["failed"], got["skipped"]) == (passed, failed, skipped)
    assert got["wall_s"] == pytest.approx(float(f"{wall:.2f}"))
    assert got["user_s"] == pytest.approx(float(f"{user:.2f}"))


@pytest.mark.parametrize("log", ["740 passed in 3.0s\n", "1.0 s wall 2.0 user\n", ""])
def test_a_log_without_both_lines_is_one_line_and_writes_nothing(tmp_path, log, capsys):
    from oc_jax.boundary import run_main

    (tmp_path / "log").write_text(log)
    out = tmp_path / "rows.jsonl"
    code = run_main(lambda: suite_time.main([str(tmp_path / "log"), "--commit", "abc",
                                             "--beside", "nothing", "--out", str(out)]), "suite_time")
    assert code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not out.exists()


def test_a_row_is_appended(tmp_path):
    (tmp_path / "log").write_text("5 passed, 1 skipped in 1.0s\n2.00 s wall 3.00 user\n")
    out = tmp_path / "rows.jsonl"
    for _ in range(2):
        assert suite_time.main([str(tmp_path / "log"), "--commit", "abc", "--beside", "nothing",
                                "--out", str(out)]) == 0
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == 2 and rows[0]["passed"] == 5 and rows[0]["beside"] == "nothing"
