"""How long the README's test command took from a fresh clone, as a committed row.

The README says what a user waits for: `python -m pytest` in a fresh clone's fresh venv. This
turns the log of one such run -- pytest's output followed by the line `/usr/bin/time -f "%e s wall
%U user"` adds -- into one row of experiments/results/suite_time/rows.jsonl (the commit tested,
passed / skipped / failed counts, wall and user CPU seconds, what else the machine was running, as
the `--beside` text says, and the machine), which the README's sentence is generated from
(experiments/paper/tables.py, `readme_suite_time`).

    python -m experiments.paper.suite_time LOG --commit HASH --beside TEXT [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from oc_jax.boundary import run_main
from oc_jax.run import provenance
from oc_jax.run.folders import TrackedFile

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "experiments/results/suite_time/rows.jsonl"
TIME = re.compile(r"^(?P<wall>[0-9.]+) s wall (?P<user>[0-9.]+) user$", re.M)
COUNT = re.compile(r"(?P<n>\d+) (?P<what>passed|failed|skipped|errors?|xfailed|xpassed|deselected)")
SUMMARY = re.compile(r"^=*\s*(\d+ (passed|failed).*) in [0-9.]+s", re.M)


def parse(text: str) -> dict[str, float | int]:
    """{passed, failed, skipped, wall_s, user_s} of one log (ValueError naming what is missing)."""
    t, s = TIME.search(text), SUMMARY.findall(text)
    if t is None or not s:
        raise ValueError("the log needs pytest's summary line and the `%e s wall %U user` line")
    counts = {m["what"].rstrip("s") if m["what"].startswith("error") else m["what"]: int(m["n"])
              for m in COUNT.finditer(s[-1][0])}
    return {"passed": counts.get("passed", 0), "failed": counts.get("failed", 0) + counts.get("error", 0),
            "skipped": counts.get("skipped", 0), "wall_s": float(t["wall"]), "user_s": float(t["user"])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", type=Path, help="pytest's output with /usr/bin/time's line")
    p.add_argument("--commit", required=True, help="the commit the fresh clone was at")
    p.add_argument("--beside", required=True,
                   help="what else ran on the machine meanwhile, e.g. 'nothing' or 'two training jobs'")
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args(argv)
    if not a.log.is_file():
        raise SystemExit(f"suite_time: log '{a.log}' is not a file")
    try:
        row = {"commit": a.commit, "command": "python -m pytest", **parse(a.log.read_text()),
               "beside": a.beside, "runtime": provenance.record()}
    except ValueError as e:
        raise SystemExit(f"suite_time: log '{a.log}': {e}") from None
    with TrackedFile(a.out) as f:  # appended
        f.write(json.dumps(row) + "\n")
    print(json.dumps({k: row[k] for k in ("commit", "passed", "failed", "skipped", "wall_s")}))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, "suite_time"))
