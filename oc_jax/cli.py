"""Command line: argument parsing only. Bad input exits 2 with one line on stderr, no traceback.

    oc-jax train [--config PATH] [--seeds N] [--set KEY=VALUE ...] [--out DIR] [--overwrite]
"""

from __future__ import annotations

import argparse
import sys

from oc_jax import config as cfg


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="oc-jax", description="Option-Critic with intra-option PPO in JAX")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train (seeds vmapped) and write a run folder")
    t.add_argument("--config", help="YAML config (default: built-in small pendulum config)")
    t.add_argument("--seeds", type=int, help="number of seeds, vmapped in one program")
    t.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override config keys, e.g. --set num_options=4 lr=1e-4")
    t.add_argument("--out", help="run folder (default runs/<env>-<k>opt-<time>)")
    t.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from oc_jax.envs.registry import UnknownEnvError
    from oc_jax.runner import RunDirError

    try:
        overrides = cfg.parse_overrides(args.set)
        if args.seeds is not None:
            overrides["num_seeds"] = args.seeds
        config = cfg.load(args.config, overrides)
        from oc_jax.runner import run

        summary = run(config, args.out, overwrite=args.overwrite, progress=not args.no_progress)
    except (cfg.ConfigError, UnknownEnvError, RunDirError) as e:
        print(f"oc-jax: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("oc-jax: interrupted", file=sys.stderr)
        return 130
    print(f"run folder: {summary['out_dir']}")
    print(f"compile {summary['compile_seconds']} s, train {summary['train_seconds']} s, "
          f"{summary['steps_per_second']:.0f} env steps/s ({summary['device']})")
    print(f"final episode return per seed: {summary['final_return']}")
    print(f"curve: {summary['out_dir']}/reward_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
