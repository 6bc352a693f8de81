"""Command line: argument parsing only. Bad input exits 2 with one line on stderr, no traceback.

    oc-jax train [--config PATH] [--seeds N] [--set KEY=VALUE ...] [--out DIR] [--overwrite]
    oc-jax train --resume RUN_DIR

Exit status: 0 done, 2 bad input (config, env, run folder, checkpoint), 3 numerical fault,
128+signal after SIGINT/SIGTERM (a checkpoint was written first).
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
    t.add_argument("--resume", metavar="RUN_DIR",
                   help="continue RUN_DIR from its last checkpoint (bit-identical to no interruption)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from oc_jax.checkpoint import CheckpointError
    from oc_jax.envs.registry import UnknownEnvError
    from oc_jax.runner import NumericalError, RunDirError

    try:
        if args.resume:
            if args.config or args.set or args.seeds is not None or args.out:
                raise cfg.ConfigError("--resume takes the run folder's own config.yaml: drop "
                                      "--config/--set/--seeds/--out")
            from pathlib import Path

            if not (Path(args.resume) / "config.yaml").is_file():
                raise CheckpointError(f"'{args.resume}' is not a run folder (no config.yaml)")
            config = cfg.load(Path(args.resume) / "config.yaml")
        else:
            overrides = cfg.parse_overrides(args.set)
            if args.seeds is not None:
                overrides["num_seeds"] = args.seeds
            config = cfg.load(args.config, overrides)
        from oc_jax.runner import run

        summary = run(config, args.resume or args.out, overwrite=args.overwrite,
                      progress=not args.no_progress, resume=bool(args.resume))
    except (cfg.ConfigError, UnknownEnvError, RunDirError, CheckpointError) as e:
        print(f"oc-jax: error: {e}", file=sys.stderr)
        return 2
    except NumericalError as e:
        print(f"oc-jax: error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("oc-jax: interrupted", file=sys.stderr)
        return 130
    if "interrupted" in summary:
        print(f"oc-jax: stopped (signal {summary['interrupted']}) after "
              f"{summary['env_steps_per_seed']} env steps per seed; checkpoint saved. Resume with: "
              f"oc-jax train --resume {summary['out_dir']}", file=sys.stderr)
        return 128 + summary["interrupted"]
    print(f"run folder: {summary['out_dir']}")
    print(f"compile {summary['compile_seconds']} s, train {summary['train_seconds']} s, "
          f"{summary['steps_per_second']:.0f} env steps/s ({summary['device']})")
    print(f"final episode return per seed: {summary['final_return']}")
    print(f"curve: {summary['out_dir']}/reward_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
