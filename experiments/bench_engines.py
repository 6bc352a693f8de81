"""The two physics engines of the Gymnasium v5 tasks, as same-run ratios, one JSONL row each.

Parts (`--parts`, default all):

* ``raw``      -- Walker2d-v5 raw stepping inside the compiled rollout: the wrapped env vmapped over
                  `--envs` envs (and `--seeds` seeds for the native engine), random actions, inside
                  one jitted `lax.scan` (experiments/bench.py's `raw_steps_per_second`), on
                  physics: native (plain loop and thread pool) and physics: mjx. Env steps/s and
                  compile seconds; ratio native / mjx.
* ``train``    -- 2-option Walker2d training at paper settings (configs/walker2d.yaml: 8 envs,
                  horizon 5000) for `--train-steps` steps through `oc-jax train`, on
                  Walker2d-v5 physics: native, Walker2d-v5 physics: mjx and the host path
                  gym:Walker2d-v5: compile s and env steps/s from each run's summary.json; ratios.
* ``default``  -- `oc-jax train` with no arguments: its compile seconds and env steps/s.

    python experiments/bench_engines.py --out experiments/results/engines/engines_cpu.jsonl

Each row names the host (CPU model, cores) and the date; run it on a quiet machine, or say what ran
beside it (`--note`).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def write(out: Path, row: dict, note: str) -> None:
    import jax

    row = {**row, "device": str(jax.devices()[0]), "cpu": _cpu(), "cores": os.cpu_count(),
           "jax": jax.__version__, "note": note,
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a") as f:
        f.write(json.dumps(row) + "\n")
    print(json.dumps(row), flush=True)


def raw(out: Path, envs: int, seeds: int, steps: int, note: str) -> None:
    from bench import raw_steps_per_second

    from oc_jax.envs import make_env

    rows = {}
    for name, physics, threads_from, batch in (
            ("native", "native", 10**9, envs), ("native_threads", "native", 1, envs),
            ("native_seeds", "native", 10**9, envs * seeds), ("mjx", "mjx", None, envs)):
        env = make_env("Walker2d-v5", physics=physics)
        threads = None
        if physics == "native":  # the process's one engine: set its thread use for this row
            e = env.unwrapped.engine
            e.threads_from, e.threads = threads_from, (os.cpu_count() or 1) if threads_from == 1 else 1
            threads = e.threads
        sps, compile_s = raw_steps_per_second(env, batch, 128, steps=steps if physics == "native"
                                              else max(128, steps // 8))
        rows[name] = sps
        write(out, {"part": "raw", "env": "Walker2d-v5", "engine": name, "batch": batch,
                    "threads": threads,
                    "env_steps_per_s": round(sps, 1), "compile_s": round(compile_s, 2)}, note)
    write(out, {"part": "raw", "ratio": "native/mjx", "value": round(rows["native"] / rows["mjx"], 2),
                "best_native_over_mjx": round(max(rows["native"], rows["native_threads"])
                                              / rows["mjx"], 2)}, note)


def _train(args: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "oc_jax", "train", *args, "--out", f"{d}/run", "--no-progress"]
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(p.stderr[-2000:])
        return json.loads(Path(f"{d}/run/summary.json").read_text())


def train(out: Path, steps: int, note: str) -> None:
    got = {}
    for name, sets in (("native", ["env=Walker2d-v5", "physics=native"]),
                       ("mjx", ["env=Walker2d-v5", "physics=mjx"]),
                       ("host", ["env=gym:Walker2d-v5", "physics=auto"])):
        s = _train(["--config", "walker2d", "--set", *sets, f"total_steps={steps}",
                    "checkpoint_every=0"])
        got[name] = s
        write(out, {"part": "train", "path": name, "config": "walker2d", "set": sets,
                    "env_steps": s["env_steps_per_seed"], "compile_s": s["compile_seconds"],
                    "train_s": s["train_seconds"], "env_steps_per_s": s["steps_per_second"]}, note)
    n = got["native"]["steps_per_second"]
    write(out, {"part": "train", "ratio": "native/mjx", "value": round(n / got["mjx"]["steps_per_second"], 2),
                "native_over_host": round(n / got["host"]["steps_per_second"], 2)}, note)


def default(out: Path, note: str) -> None:
    s = _train([])
    write(out, {"part": "default", "env": s["env"], "compile_s": s["compile_seconds"],
                "train_s": s["train_seconds"], "env_steps_per_s": s["steps_per_second"],
                "final_return": s["final_return"]}, note)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "experiments/results/engines/engines_cpu.jsonl")
    ap.add_argument("--parts", nargs="+", default=["raw", "train", "default"],
                    choices=["raw", "train", "default"])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--raw-steps", type=int, default=1024)
    ap.add_argument("--train-steps", type=int, default=30_000)
    ap.add_argument("--note", default="")
    a = ap.parse_args()
    import oc_jax  # noqa: F401  (XLA:CPU flag before jax initialises)

    if "raw" in a.parts:
        raw(a.out, a.envs, a.seeds, a.raw_steps, a.note)
    if "train" in a.parts:
        train(a.out, a.train_steps, a.note)
    if "default" in a.parts:
        default(a.out, a.note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
