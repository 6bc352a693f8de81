"""`python -m experiments.bench <name> [args]`: run one speed benchmark (`--help` lists them).

Each benchmark is a module of this package with `main(argv)`; `<name> --help` shows its arguments.
The module is imported only once its name is known (`importlib.import_module`), so that a benchmark
that sets XLA flags before jax starts (sharding --cpu-devices) gets to do so.
"""

from __future__ import annotations

import importlib
import sys

# name -> what it measures (the first line of the module's docstring says more)
BENCHMARKS = {
    "step": "training steps/s vs the raw env-stepping ceiling, brax PPO and SB3",
    "autoreset": "what the fresh-key auto-reset costs on raw vmapped stepping",
    "checkpoint": "time per checkpoint against the time per chunk",
    "engines": "the two physics engines (native, mjx) of the Gymnasium v5 tasks",
    "host": "host envs (gymnasium, PyFlyt): raw vector-env steps/s vs training steps/s",
    "quadx": "QuadX-Waypoints: the JAX twin beside host PyFlyt",
    "sharding": "the sharded code path on one device, and scaling over N devices",
    "sweep": "sweep-shaped programs (many agents at paper settings) vs raw stepping",
    "profile": "where one paper-setting iteration spends its time",
    "isa": "XLA's CPU instruction-set cap (AVX2) against none: seconds and whether the metrics move",
}


def usage() -> str:
    width = max(map(len, BENCHMARKS))
    rows = "\n".join(f"  {n:<{width}}  {d}" for n, d in BENCHMARKS.items())
    return ("usage: python -m experiments.bench <name> [args]   (<name> --help: its arguments)\n\n"
            f"benchmarks:\n{rows}\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), end="")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in BENCHMARKS:
        print(f"experiments.bench: unknown benchmark '{name}' (allowed: {', '.join(BENCHMARKS)})",
              file=sys.stderr)
        return 2
    from oc_jax.quiet import configure_runtime

    configure_runtime()  # the XLA:CPU flag, before jax initialises its backend
    sys.argv[0] = f"experiments.bench {name}"  # argparse's prog in the benchmark's usage line
    rc = importlib.import_module(f"experiments.bench.{name}").main(rest)
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "bench"))
