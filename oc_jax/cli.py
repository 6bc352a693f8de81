"""Command line: argument parsing only. Bad input exits 2 with one line on stderr, no traceback.

    oc-jax train [--config PATH] [--seeds N] [--set KEY=VALUE ...] [--out DIR] [--overwrite]
    oc-jax train --resume RUN_DIR
    oc-jax sweep [SPEC.yaml] [--config PATH] [--set K=V ...] [--options 1 2 4] [--seeds N]
                 [--grid lr=1e-4,3e-4 ...] [--out DIR] [--only K=V ...] [--overwrite]
    oc-jax sweep --resume SWEEP_DIR [--only K=V ...]
    oc-jax plot RUN_OR_SWEEP_DIR ... [--out PNG] [--bin 5000] [--title TEXT]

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
    w = sub.add_parser("sweep", help="a grid of options x hyper-parameters x seeds, one program per shape")
    w.add_argument("spec", nargs="?", help="sweep spec YAML (keys: config, set, options, seeds, grid)")
    w.add_argument("--config", help="base config YAML (overrides the spec's 'config')")
    w.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override base config keys")
    w.add_argument("--options", nargs="+", type=int, help="num_options values, e.g. --options 1 2 4")
    w.add_argument("--seeds", type=int, help="number of seeds per setting (seed .. seed+N-1)")
    w.add_argument("--grid", nargs="+", default=[], metavar="KEY=V1,V2", action="extend",
                   help="more grid axes, e.g. --grid lr=1e-4,3e-4 eta=0,0.01 (traced keys are vmapped)")
    w.add_argument("--out", help="sweep folder (default runs/sweep-<env>-<time>)")
    w.add_argument("--overwrite", action="store_true", help="replace an existing sweep folder")
    w.add_argument("--resume", metavar="SWEEP_DIR", help="run the cells of SWEEP_DIR not yet finished")
    w.add_argument("--only", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="run only the cells with these grid values (e.g. num_options=2 seed=0)")
    w.add_argument("--compile-workers", type=int,
                   help="programs compiled ahead in threads (default: 0 on CPU, up to 4 on a GPU)")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    pl = sub.add_parser("plot", help="redraw binned reward curves (mean, 95%% CI) from finished runs")
    pl.add_argument("dirs", nargs="+", metavar="DIR", help="run folders and/or sweep folders")
    pl.add_argument("--out", help="output PNG/PDF (default: DIR/curves.png for one folder, else "
                    "curves.png)")
    pl.add_argument("--bin", type=int, default=5000, help="env steps per bin (default 5000, the paper's)")
    pl.add_argument("--title", help="figure title")
    return p


def _sweep(args) -> int:
    from oc_jax import sweep

    if args.resume:
        if args.spec or args.config or args.set or args.options or args.seeds or args.grid or args.out:
            raise cfg.ConfigError("--resume takes the sweep folder's own sweep.yaml: drop the spec, "
                                  "--config/--set/--options/--seeds/--grid/--out")
        spec, out = None, args.resume
    else:
        spec = sweep.make_spec(args.spec, args.config, cfg.parse_overrides(args.set), args.options,
                               args.seeds, sweep.parse_grid(args.grid))
        import time

        out = args.out or f"runs/sweep-{spec.base['env'].replace(':', '_').replace('/', '_')}-" \
                          f"{time.strftime('%Y%m%d-%H%M%S')}"
    s = sweep.run_sweep(spec, out, resume=bool(args.resume), overwrite=args.overwrite,
                        only=sweep.parse_only(args.only), progress=not args.no_progress,
                        compile_workers=args.compile_workers)
    print(f"sweep folder: {s['out_dir']}  ({s['cells']} cells: {s['done']} done, {s['failed']} failed, "
          f"{s['pending']} pending; this call ran {s['ran']}, skipped {s['skipped']} finished, "
          f"{s['wall_seconds']} s)")
    if s["interrupted"] is not None:
        print(f"oc-jax: stopped (signal {s['interrupted']}); unfinished cells rerun with: "
              f"oc-jax sweep --resume {s['out_dir']}", file=sys.stderr)
        return 128 + s["interrupted"]
    if s["done"]:
        print(f"table: {s['out_dir']}/cells.csv  curves: {s['out_dir']}/curves.png")
    return 0


def _plot(args) -> int:
    from pathlib import Path

    from oc_jax import sweep
    from oc_jax.runner import RunDirError, plot_curves, read_metrics

    groups: dict = {}
    for d in args.dirs:
        p = Path(d)
        if (p / sweep.SWEEP_FILE).is_file():
            for label, rows in sweep.curves(p).items():
                groups[f"{p.name}: {label}" if len(args.dirs) > 1 else label] = rows
        elif (p / "metrics.jsonl").is_file():
            groups[p.name] = read_metrics(p)
        else:
            raise RunDirError(f"'{d}' is neither a run folder (metrics.jsonl) nor a sweep folder "
                              f"({sweep.SWEEP_FILE})")
    if not any(groups.values()):
        raise RunDirError("no finished runs to plot in " + ", ".join(args.dirs))
    if args.bin < 1:
        raise cfg.ConfigError(f"--bin: must be an integer >= 1 (got {args.bin})")
    out = Path(args.out) if args.out else (Path(args.dirs[0]) / "curves.png" if len(args.dirs) == 1
                                           else Path("curves.png"))
    plot_curves(groups, out, args.title or ", ".join(Path(d).name for d in args.dirs),
                bin_steps=args.bin)
    print(f"curves: {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from oc_jax.checkpoint import CheckpointError
    from oc_jax.envs.registry import UnknownEnvError
    from oc_jax.runner import NumericalError, RunDirError
    from oc_jax.sweep import SweepError

    try:
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "plot":
            return _plot(args)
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
    except (cfg.ConfigError, UnknownEnvError, RunDirError, CheckpointError, SweepError) as e:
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
