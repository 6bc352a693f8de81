"""What capping XLA's CPU instruction set at AVX2 costs and changes: the same small trainings run
with the cap (`OC_JAX_CPU_ISA=AVX2`, the default on x86-64) and without it (`native`: the widest
vectors the CPU has), alternately, in fresh processes; each row has the train and compile seconds
and the sha256 of metrics.jsonl (rows canonical: keys sorted), so a row says both the price and
whether the numbers moved.

    python -m experiments.bench isa [--runs default walker2d quadx_twin] [--settings AVX2 native]
                                    [--repeats 2] [--out DIR]

Run on two machines with the same library versions (under `taskset -c 0,1` too: the row records
the cores the process may use), the rows say whether the capped runs are bit-identical across
machines (docs/benchmarks.md, "XLA CPU instruction set", reads every OUT/*.jsonl of
experiments/results/isa).

Rows go to OUT/isa_cpu.jsonl as they are measured (with the machine from oc_jax.run.provenance);
OUT/isa_cpu.md is the table of this call: per run, the median train seconds of each setting,
their ratio, and whether the metrics hashes agree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from oc_jax.run import folders, provenance
from oc_jax.run.folders import write_text

ROOT = Path(__file__).resolve().parents[2]
RUNS = {  # name -> oc-jax train arguments (small, every engine kind: C engine, the JAX twin)
    "default": ["--set", "env=InvertedPendulum-v5", "physics=auto", "total_steps=50000"],
    "walker2d": ["--config", "walker2d", "--seeds", "4", "--set", "total_steps=50000"],
    "quadx_twin": ["--config", "quadx_twin", "--seeds", "2", "--set", "total_steps=30000"],
}
SETTINGS = ("AVX2", "native")


def canonical_sha(path: Path) -> str:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return hashlib.sha256("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows).encode()).hexdigest()


def one(name: str, isa: str, work: Path) -> dict:
    out = work / f"{name}-{isa}"
    env = {**os.environ, "OC_JAX_CPU_ISA": isa}
    env["XLA_FLAGS"] = " ".join(t for t in env.get("XLA_FLAGS", "").split()
                                if not t.startswith("--xla_cpu_max_isa="))
    subprocess.run([sys.executable, "-m", "oc_jax", "train", *RUNS[name], "--out", str(out),
                    "--no-progress"], check=True, cwd=ROOT, env=env, capture_output=True)
    s = json.loads((out / "summary.json").read_text())
    return {"run": name, "isa": isa, "cmd": "oc-jax train " + " ".join(RUNS[name]),
            "train_seconds": s["train_seconds"], "compile_seconds": s["compile_seconds"],
            "metrics_sha256": canonical_sha(out / "metrics.jsonl"), "runtime": s.get("runtime")}


def table(rows: list[dict]) -> str:
    lines = ["| run | train s, AVX2 cap | train s, native | native / AVX2 | metrics equal |",
             "|---|---|---|---|---|"]
    for name in dict.fromkeys(r["run"] for r in rows):
        by = {i: [r for r in rows if r["run"] == name and r["isa"] == i] for i in SETTINGS}
        if not all(by.values()):
            continue
        med = {i: statistics.median(r["train_seconds"] for r in by[i]) for i in SETTINGS}
        same = len({r["metrics_sha256"] for i in SETTINGS for r in by[i]}) == 1
        lines.append(f"| {by['AVX2'][0]['cmd']} | {med['AVX2']:.2f} | {med['native']:.2f} | "
                     f"{med['native'] / med['AVX2']:.3f} | {'yes' if same else 'no'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", nargs="+", choices=tuple(RUNS), default=list(RUNS))
    p.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS),
                   help="the caps to run (default both)")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "isa"))
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name in a.runs:
            for rep in range(a.repeats):
                order = [i for i in SETTINGS if i in a.settings]
                for isa in (order if rep % 2 == 0 else order[::-1]):  # ABBA: drift cancels
                    r = {**one(name, isa, Path(d) / str(rep)), "repeat": rep,
                         "machine": provenance.describe(provenance.record())}
                    rows.append(r)
                    with folders.TrackedFile(out / "isa_cpu.jsonl") as f:
                        f.write(json.dumps(r) + "\n")
                    print(json.dumps({k: r[k] for k in ("run", "isa", "train_seconds",
                                                        "metrics_sha256")}), flush=True)
    write_text(out / "isa_cpu.md", table(rows))
    print(table(rows), end="")
    return 0
