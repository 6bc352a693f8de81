"""Record (or check) the sha256 of metrics.jsonl for a few small runs: refactors must keep them.

    python tests/golden/record.py --write   # record this jax version's hashes
    python tests/golden/record.py           # rerun and compare (exit 1 on a mismatch)

tests/golden/metrics_sha256.json holds one set of hashes per machine and jax version
({"machines": {machine: {jax version: {run: sha256}}}}). XLA's CPU code generation depends on the
CPU it compiles for (its model and vector extensions), and each jax release may change the last
bits, so the same run can hash differently on another CPU or jax: `machine()` names the CPU
(architecture, model name, AVX-512 or not, and the instruction-set cap XLA runs under:
oc_jax.quiet.cpu_isa_setting, AVX2 unless OC_JAX_CPU_ISA says otherwise), `--write` records (or
replaces) only the running machine's and jax version's entry, and a check compares against that
entry. A new machine's entry must be recorded from a commit known to be good (the commit before a
refactor), never from the refactor itself. tests/test_golden.py checks the same runs and skips,
naming the machine, where no entry exists.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).parent
GOLDEN = HERE / "metrics_sha256.json"

# name -> oc-jax train arguments (small: a few updates each; every setting spelled out, so that
# changing a shipped config or a default does not change what is checked)
# The pendulum_* runs are brax's MJX port (env=inverted_pendulum, the default before the default
# moved to Gymnasium's InvertedPendulum-v5); default_v5_2opt is today's default env on the CPU
# (physics auto -> MuJoCo's C engine).
RUNS: dict[str, list[str]] = {
    "pendulum_2opt": ["--set", "env=inverted_pendulum", "total_steps=8192"],
    "pendulum_4opt_2seeds": ["--seeds", "2", "--set", "env=inverted_pendulum", "num_options=4",
                             "total_steps=4096", "horizon=1024", "num_minibatches=8"],
    "default_v5_2opt": ["--set", "env=InvertedPendulum-v5", "physics=auto", "total_steps=8192"],
    "pendulum_ppo": ["--set", "env=inverted_pendulum", "algo=ppo", "num_options=1", "total_steps=4096",
                     "num_envs=8", "horizon=2048", "update_epochs=10", "num_minibatches=32", "advantage=gae",
                     "gae_lambda=0.95", "gamma=0.99", "lr=0.0003", "anneal_lr=true", "clip_eps=0.2",
                     "clip_value_loss=true", "vf_coef=0.5", "ent_coef=0.0", "max_grad_norm=0.5",
                     "global_grad_clip=true", "normalize_obs=true", "normalize_reward=true",
                     "normalize_advantage=true", "iters_per_chunk=4"],
    "host_pendulum_v1": ["--set", "env=gym:Pendulum-v1", "total_steps=1024", "horizon=512",
                         "num_envs=2", "num_minibatches=4"],
}


def machine() -> str:
    """The CPU that XLA compiles for, e.g. 'x86_64 AMD EPYC avx512 isa=AVX2' (from /proc/cpuinfo)."""
    model, flags = platform.processor() or "cpu", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = " ".join(value.split())
            elif key.strip() == "flags":
                flags = set(value.split())
            if model != "cpu" and flags:
                break
    except OSError:
        pass
    sys.path.insert(0, str(HERE.parent.parent))
    from oc_jax.quiet import cpu_isa_setting  # the XLA:CPU instruction-set cap the runs get

    return (f"{platform.machine()} {model}" + (" avx512" if "avx512f" in flags else "")
            + f" isa={cpu_isa_setting()}")


def version() -> str:
    from importlib.metadata import version as v

    return v("jax")


def load() -> dict:
    """The golden file: {"machines": {machine: {jax version: {run name: sha256}}}}."""
    if not GOLDEN.is_file():
        return {"machines": {}}
    return json.loads(GOLDEN.read_text())


def recorded() -> dict[str, str]:
    """This machine's and jax version's hashes ({} where none were recorded)."""
    return load()["machines"].get(machine(), {}).get(version(), {})


def sha(path: Path) -> str:
    """sha256 of metrics.jsonl's rows in canonical form (each row's keys sorted, values as JSON
    writes them): the numbers and names are what is checked, not the order in which a row's keys
    were written."""
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    text = "".join(json.dumps(row, sort_keys=True) + "\n" for row in rows)
    return hashlib.sha256(text.encode()).hexdigest()


def run(name: str, out: Path) -> str:
    cmd = [sys.executable, "-m", "oc_jax", "train", *RUNS[name], "--out", str(out / name),
           "--no-progress"]
    subprocess.run(cmd, check=True, cwd=HERE.parent.parent, capture_output=True)
    return sha(out / name / "metrics.jsonl")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true")
    ap.add_argument("names", nargs="*", default=list(RUNS))
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        got = {n: run(n, Path(d)) for n in a.names}
    golden = load()
    if a.write:
        mine = golden["machines"].setdefault(machine(), {})
        mine[version()] = {**mine.get(version(), {}), **got}
        golden["machines"] = {m: dict(sorted(v.items())) for m, v in sorted(golden["machines"].items())}
        GOLDEN.write_text(json.dumps(golden, indent=2) + "\n")
        print(json.dumps(got, indent=2))
        return 0
    want = recorded()
    if not want:
        print(f"no hashes recorded for jax {version()} on '{machine()}' (recorded: "
              f"{json.dumps({m: list(v) for m, v in golden['machines'].items()})}); record them "
              "with --write from a commit known to be good")
        return 1
    bad = [n for n in got if got[n] != want.get(n)]
    print("mismatch: " + ", ".join(bad) if bad else "all match")
    return 1 if bad else 0

if __name__ == "__main__":
    sys.exit(main())
