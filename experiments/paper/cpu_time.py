"""The CPU time of the full-size figure runs, from `/usr/bin/time -v` reports, as committed rows.

The full-size Figure 1 / Figure 2 panels ran on the 2-core CPU under `/usr/bin/time -v`, one figures
command per panel; this turns each report into one row of experiments/results/figures/cpu_time.jsonl
(panel, the command, user and system CPU seconds, wall seconds, peak memory, the CPU share the job
got, and the machine), which the results tables read.

    python -m experiments.paper.cpu_time PANEL=TIME_REPORT ... [--out FILE]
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
FIELDS = {"Command being timed": "command", "User time (seconds)": "user_s",
          "System time (seconds)": "sys_s", "Percent of CPU this job got": "cpu_percent",
          "Elapsed (wall clock) time (h:mm:ss or m:ss)": "wall", "Maximum resident set size (kbytes)":
          "max_rss_kb"}


def parse(text: str) -> dict:
    """The fields of one `/usr/bin/time -v` report (wall as seconds, the command unquoted)."""
    out: dict = {}
    for line in text.splitlines():
        key, _, value = line.strip().rpartition(": ")
        if key in FIELDS:
            out[FIELDS[key]] = value.strip()
    if set(out) != set(FIELDS.values()):
        raise SystemExit(f"cpu_time: not a complete /usr/bin/time -v report (has {sorted(out)})")
    parts = [float(x) for x in out.pop("wall").split(":")]
    wall = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
    cmd = re.sub(r"^nice -n \d+ ", "", out["command"].strip('"'))
    return {"command": cmd, "user_s": float(out["user_s"]), "sys_s": float(out["sys_s"]),
            "wall_s": round(wall, 1), "cpu_percent": float(out["cpu_percent"].rstrip("%")),
            "max_rss_mb": round(int(out["max_rss_kb"]) / 1024, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("reports", nargs="+", metavar="PANEL=TIME_REPORT")
    p.add_argument("--out", default=str(ROOT / "experiments/results/figures/cpu_time.jsonl"))
    a = p.parse_args(argv)
    machine = provenance.record()
    rows = []
    for item in a.reports:
        panel, _, path = item.partition("=")
        if not panel or not Path(path).is_file():
            raise SystemExit(f"cpu_time: '{item}': must be PANEL=FILE with FILE a /usr/bin/time -v report")
        rows.append({"panel": panel, **parse(Path(path).read_text()), "runtime": machine})
    with TrackedFile(Path(a.out)) as f:  # appended
        for r in rows:
            f.write(json.dumps(r) + "\n")
    for r in rows:
        print(json.dumps({k: r[k] for k in ("panel", "user_s", "sys_s", "wall_s")}))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, "cpu_time"))
