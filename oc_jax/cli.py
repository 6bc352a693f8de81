"""Command line: argument parsing only. Bad input exits 2 with one line on stderr, no traceback.

    oc-jax train [--config PATH] [--seeds N] [--devices N|all] [--set KEY=VALUE ...] [--out DIR]
                 [--overwrite] [--distributed]
    oc-jax train --resume RUN_DIR [--distributed]
    oc-jax sweep [SPEC.yaml] [--config PATH] [--set K=V ...] [--options 1 2 4] [--seeds N]
                 [--grid lr=1e-4,3e-4 ...] [--out DIR] [--only K=V ...] [--overwrite]
    oc-jax sweep --resume SWEEP_DIR [--only K=V ...]
    oc-jax plot RUN_OR_SWEEP_DIR ... [--out PNG] [--bin 5000] [--title TEXT]
    oc-jax eval RUN_DIR [--episodes N] [--deterministic] [--seed S] [--agent SEED] [--env ENV] [--out DIR]
                [--overwrite]
    oc-jax plot-options RUN_DIR [--eval DIR] [--episode K]
    oc-jax render RUN_DIR [--eval DIR] [--episode K] [--out FILE.gif|.mp4] [--fps F] [--size W H]
    oc-jax envs                     the device envs (sizes), how to name host envs, built-in configs
    oc-jax config [--config C] [--set K=V ...]   every key: value, kind, allowed values

Every argument is checked before anything is written or compiled (oc_jax/run/preflight.py): a bad
one is one line on stderr and exit status 2, with no file created or changed.

Exit status: 0 done, 2 bad input (config, env, run folder, checkpoint), 3 numerical fault,
4 no headless OpenGL for `render` (the message says how to get one), 128+signal after SIGINT/SIGTERM
(a checkpoint was written first, or, before the first one, the run folder was rolled back).
`train --resume` on a finished run prints one line and exits 0, changing nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from oc_jax.core import config as cfg

CACHE_ENV = "OC_JAX_COMPILE_CACHE"


def enable_compile_cache(path: str | None) -> None:
    """Turn on JAX's persistent compilation cache in `path` (every program, however fast it
    compiled); None: off. An unusable folder is a ConfigError naming the flag."""
    if not path:
        return
    import jax

    p = os.path.abspath(path)
    if (os.path.exists(p) and not os.path.isdir(p)) or not os.access(
            p if os.path.isdir(p) else os.path.dirname(p) or ".", os.W_OK):
        raise cfg.ConfigError(f"--compile-cache / ${CACHE_ENV}: must be a writable folder (got {path!r})")
    jax.config.update("jax_compilation_cache_dir", p)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), as every other bad input."""

    def error(self, message: str):
        self.exit(2, f"oc-jax: error: {self.prog}: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="oc-jax", description="Option-Critic with intra-option PPO in JAX")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train (seeds vmapped) and write a run folder")
    t.add_argument("--config", help="YAML config, or a built-in config's name (e.g. hopper; see "
                                    "oc-jax envs); default: a small pendulum run")
    t.add_argument("--seeds", type=int, help="number of seeds, vmapped in one program")
    t.add_argument("--devices", metavar="N|all",
                   help="devices to shard seeds and envs over (config key 'devices'; default all)")
    t.add_argument("--distributed", action="store_true",
                   help="multi-process run: call jax.distributed.initialize() first (SLURM/Open MPI "
                        "auto-detected, else JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID)")
    t.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override config keys, e.g. --set num_options=4 lr=1e-4")
    t.add_argument("--out", help="run folder (default runs/<env>-<k>opt-<time>)")
    t.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--compile-cache", metavar="DIR", default=os.environ.get(CACHE_ENV),
                   help=f"JAX persistent compilation cache folder (default ${CACHE_ENV}; unset: off)")
    t.add_argument("--resume", metavar="RUN_DIR",
                   help="continue RUN_DIR from its last checkpoint (bit-identical to no interruption)")
    w = sub.add_parser("sweep", help="a grid of options x hyper-parameters x seeds, one program per shape")
    w.add_argument("spec", nargs="?", help="sweep spec YAML or a built-in spec's name (keys: config, "
                                           "set, options, seeds, grid; config: relative to the spec)")
    w.add_argument("--config", help="base config YAML or built-in name (overrides the spec's 'config')")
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
    w.add_argument("--compile-cache", metavar="DIR", default=os.environ.get(CACHE_ENV),
                   help=f"JAX persistent compilation cache folder (default ${CACHE_ENV}; unset: off)")
    w.add_argument("--no-pack", action="store_true",
                   help="one program per option count (default: option counts packed into one "
                        "max_options-wide program, num_options traced)")
    w.add_argument("--compile-workers", type=int,
                   help="programs compiled ahead in threads (default: 0 on CPU, up to 4 on a GPU)")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    pl = sub.add_parser("plot", help="redraw binned reward curves (mean, 95%% CI) from finished runs")
    pl.add_argument("dirs", nargs="+", metavar="DIR", help="run folders and/or sweep folders")
    pl.add_argument("--out", help="output PNG/PDF (default: DIR/curves.png for one folder, else "
                    "curves.png)")
    pl.add_argument("--bin", type=int, default=5000, help="env steps per bin (default 5000, the paper's)")
    pl.add_argument("--title", help="figure title")
    e = sub.add_parser("eval", help="evaluate a trained run: returns and per-step option traces")
    e.add_argument("run_dir", metavar="RUN_DIR")
    e.add_argument("--episodes", type=int, default=10, help="episodes, played in parallel (10)")
    e.add_argument("--deterministic", action="store_true",
                   help="mean action and greedy option choice (terminations still sampled)")
    e.add_argument("--seed", type=int, default=0, help="evaluation RNG seed (0)")
    e.add_argument("--agent", type=int, help="which training seed's agent (default: the first)")
    e.add_argument("--env", help="evaluate in this env instead of the trained one (same observation and "
                                 "action sizes), e.g. a quadx_waypoints run in pyflyt:QuadX-Waypoints-v4")
    e.add_argument("--out", help="output folder (default RUN_DIR/eval)")
    e.add_argument("--overwrite", action="store_true", help="replace an existing evaluation")
    for name, help_ in (("plot-options", "plots of what the options do (PNG, into RUN_DIR/plots)"),
                        ("render", "video (GIF/MP4) of an evaluation episode, the active option drawn")):
        q = sub.add_parser(name, help=help_)
        q.add_argument("run_dir", metavar="RUN_DIR")
        q.add_argument("--eval", dest="eval_dir",
                       help="evaluation folder (default RUN_DIR/eval; evaluated first if missing)")
        q.add_argument("--episode", type=int, default=0, help="which evaluation episode (0)")
        if name == "render":
            q.add_argument("--out", help="video file (default <eval>/episode<K>.gif; .mp4 needs "
                                         "imageio-ffmpeg)")
            q.add_argument("--fps", type=float, help="frames per second (default: real time)")
            q.add_argument("--size", type=int, nargs=2, default=(480, 360), metavar=("W", "H"))
            q.add_argument("--max-frames", type=int, default=1000, help="render at most this many")
    sub.add_parser("envs", help="list the device envs, how to name host envs, and the built-in configs")
    c = sub.add_parser("config", help="print every config key: value, kind (static/traced/host), allowed")
    c.add_argument("--config", help="YAML config or built-in name (default: the built-in defaults)")
    c.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override config keys")
    return p


def _reference(args) -> int:
    """envs / config: listings generated from the registry and the config module."""
    from oc_jax.report import reference

    if args.command == "envs":
        print(reference.envs_text())
        return 0
    config = cfg.load(args.config, cfg.parse_overrides(args.set))
    print(reference.config_text(config, args.config))
    return 0


def _sweep(args) -> int:
    from oc_jax.run import preflight, sweep

    if args.compile_workers is not None:
        preflight.check_count(args.compile_workers, "--compile-workers", 0, 64)
    if args.resume:
        if args.spec or args.config or args.set or args.options or args.seeds or args.grid or args.out:
            raise cfg.ConfigError("--resume takes the sweep folder's own sweep.yaml: drop the spec, "
                                  "--config/--set/--options/--seeds/--grid/--out")
        spec, out = None, args.resume
        checked = sweep.read_spec(out)
        if not os.access(out, os.W_OK | os.X_OK):
            raise preflight.InputError(f"--resume '{out}': folder is not writable")
    else:
        spec = checked = sweep.make_spec(args.spec, args.config, cfg.parse_overrides(args.set),
                                         args.options, args.seeds, sweep.parse_grid(args.grid))
        import time

        out = args.out or f"runs/sweep-{spec.base['env'].replace(':', '_').replace('/', '_')}-" \
                          f"{time.strftime('%Y%m%d-%H%M%S')}"
        preflight.check_new_dir(out, args.overwrite, what="sweep folder")
    chosen = sweep.select(sweep.cells(checked), sweep.parse_only(args.only))
    for env in sorted({c.config.env for c in chosen}):  # each env builds (host envs: one made)
        preflight.check_env(next(c.config for c in chosen if c.config.env == env))
    if not args.resume:  # the base config's total_steps as requested (spec file, --config, --set)
        import yaml

        d = yaml.safe_load(Path(args.spec).read_text()) or {} if args.spec else {}
        req = cfg.load_dict(args.config or d.get("config"),
                            {**(d.get("set") or {}), **cfg.parse_overrides(args.set)})
        note = cfg.total_steps_note(req.get("total_steps", cfg.Config.total_steps),
                                    cfg.from_dict(spec.base))
        if note:
            print(f"oc-jax: note: {note}", file=sys.stderr)
    from oc_jax.run.loop import Interrupted

    try:
        s = sweep.run_sweep(spec, out, resume=bool(args.resume), overwrite=args.overwrite,
                            only=sweep.parse_only(args.only), progress=not args.no_progress,
                            compile_workers=args.compile_workers, pack=not args.no_pack)
    except Interrupted as e:
        if (Path(out) / sweep.SWEEP_FILE).is_file():
            e.args = (f"{e}; unfinished cells rerun with: oc-jax sweep --resume {out}",)
        raise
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
    from oc_jax.report.plots import plot_curves
    from oc_jax.run import preflight, sweep
    from oc_jax.run.folders import RunDirError
    from oc_jax.run.metrics import has_metrics, read_metrics

    preflight.check_count(args.bin, "--bin")
    for d in args.dirs:
        if not ((Path(d) / sweep.SWEEP_FILE).is_file() or has_metrics(d)):
            raise RunDirError(f"'{d}' is neither a run folder (metrics.jsonl) nor a sweep folder "
                              f"({sweep.SWEEP_FILE})")
    out = Path(args.out) if args.out else (Path(args.dirs[0]) / "curves.png" if len(args.dirs) == 1
                                           else Path("curves.png"))
    preflight.check_new_file(out, (".png", ".pdf", ".svg"))
    groups: dict = {}
    for d in args.dirs:
        p = Path(d)
        try:
            if (p / sweep.SWEEP_FILE).is_file():
                for label, rows in sweep.curves(p).items():
                    groups[f"{p.name}: {label}" if len(args.dirs) > 1 else label] = rows
            else:
                groups[p.name] = read_metrics(p)
        except (OSError, ValueError, KeyError, TypeError) as e:  # ValueError: a corrupt JSON line
            raise RunDirError(f"'{d}': its metrics cannot be read ({type(e).__name__}: "
                              f"{(str(e).splitlines() or [''])[0][:120]})") from None
    if not any(groups.values()):
        raise RunDirError("no finished runs to plot in " + ", ".join(args.dirs))
    plot_curves(groups, out, args.title or ", ".join(Path(d).name for d in args.dirs),
                bin_steps=args.bin)
    print(f"curves: {out}")
    return 0


MAX_EVAL_EPISODES = 10_000  # eval plays its episodes in parallel, one batch


def _check_analysis(args) -> None:
    """Pre-flight of eval / plot-options / render: every argument, before anything is written."""
    import json

    from oc_jax.core.config import INT32_MAX
    from oc_jax.envs.mjx import BRAX_ENVS
    from oc_jax.report.evaluate import EVAL_DIR, EvalError
    from oc_jax.run import checkpoint, preflight

    run_dir = Path(args.run_dir)
    config = preflight.check_run_dir(run_dir)
    if args.command == "eval":
        preflight.check_count(args.episodes, "--episodes", 1, MAX_EVAL_EPISODES)
        preflight.check_count(args.seed, "--seed", 0, INT32_MAX)
        seeds = list(range(config.seed, config.seed + config.num_seeds))
        if args.agent is not None and args.agent not in seeds:
            raise preflight.InputError(f"--agent {args.agent}: must be one of the run's seeds "
                                       f"{seeds[0]}..{seeds[-1]}")
        checkpoint.verify(run_dir)
        preflight.check_new_dir(args.out or run_dir / EVAL_DIR, args.overwrite,
                                what="evaluation folder", hint="pass --out for another one or --overwrite")
        return
    preflight.check_count(args.episode, "--episode", 0, INT32_MAX)
    eval_dir = Path(args.eval_dir) if args.eval_dir else run_dir / EVAL_DIR
    if (eval_dir / "trace.csv").is_file():
        try:
            n = int(json.loads((eval_dir / "eval.json").read_text())["episodes"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise EvalError(f"--eval '{eval_dir}': its eval.json cannot be read ({type(e).__name__})") \
                from None
    elif args.eval_dir:
        raise EvalError(f"--eval '{eval_dir}': holds no evaluation (no trace.csv)")
    else:  # evaluated first (10 episodes) into RUN_DIR/eval
        n = 10
        if args.command == "render":
            checkpoint.verify(run_dir)
        preflight.check_new_dir(eval_dir, False, what="evaluation folder",
                                hint="pass --eval for the evaluation to use")
    if args.episode >= n:
        raise preflight.InputError(f"--episode {args.episode}: must be in 0..{n - 1} (the evaluation's "
                                   "episodes)")
    if args.command == "plot-options":
        from oc_jax.report.plots import PLOT_DIR

        preflight.check_new_dir(run_dir / PLOT_DIR, overwrite=True, flag="RUN_DIR/plots")
        return
    pyflyt = config.env.startswith("pyflyt:")
    if not pyflyt and config.env not in BRAX_ENVS:
        raise EvalError(f"env '{config.env}' has no MuJoCo model to render (renderable: "
                        f"{', '.join(BRAX_ENVS)} and pyflyt:<id>)")
    preflight.check_positive(args.fps, "--fps")
    preflight.check_count(args.size[0], "--size W", 1, 8192)
    preflight.check_count(args.size[1], "--size H", 1, 8192)
    preflight.check_count(args.max_frames, "--max-frames")
    default = f"episode{args.episode}_trajectory.png" if pyflyt else f"episode{args.episode}.gif"
    preflight.check_new_file(args.out or eval_dir / default, (".png", ".pdf") if pyflyt
                             else (".gif", ".mp4"), exist_ok=False)


def _analysis_command(args) -> int:
    """eval / plot-options / render."""
    from oc_jax.report.evaluate import EVAL_DIR, run_eval
    from oc_jax.run.checkpoint import CheckpointError

    if args.command == "eval":
        s = run_eval(args.run_dir, args.episodes, args.deterministic, args.seed, args.agent,
                     args.out, args.overwrite, args.env)
        st = s["option_stats"]
        print(f"eval: {s['episodes']} episode(s) of seed {s['agent_seed']}'s agent "
              f"({'deterministic' if s['deterministic'] else 'stochastic'}, seed {s['seed']}): "
              f"return {s['return_mean']:.1f} +- {s['return_std']:.1f}; option usage "
              f"{[round(u, 3) for u in st['option_usage']]}, mean duration {st['option_duration']}")
        print(f"written to {s['out_dir']}")
        return 0
    eval_dir = Path(args.eval_dir) if args.eval_dir else Path(args.run_dir) / EVAL_DIR
    if not (eval_dir / "trace.csv").is_file():
        if args.eval_dir:
            from oc_jax.report.evaluate import EvalError

            raise EvalError(f"'{eval_dir}' holds no evaluation (no trace.csv)")
        print(f"no evaluation in {eval_dir}: evaluating 10 episodes first (oc-jax eval)", file=sys.stderr)
        try:
            run_eval(args.run_dir, out=eval_dir)
        except CheckpointError as e:  # e.g. a sweep cell: no checkpoint, training plots only
            if args.command != "plot-options":
                raise
            print(f"oc-jax: cannot evaluate ({e}); plotting the training statistics only",
                  file=sys.stderr)
            eval_dir = None
    if args.command == "plot-options":
        from oc_jax.report.plots import plot_options

        for path in plot_options(args.run_dir, eval_dir, args.episode):
            print(path)
        return 0
    from oc_jax.report.render import render_episode

    print(render_episode(args.run_dir, eval_dir, args.episode, args.out, args.fps,
                         tuple(args.size), args.max_frames))
    return 0


def _bad_input() -> tuple[type[Exception], ...]:
    """The exceptions that mean bad input (exit 2): each carries one line naming what is wrong."""
    from oc_jax.envs.host import HostEnvError
    from oc_jax.envs.registry import UnknownEnvError
    from oc_jax.report.evaluate import EvalError
    from oc_jax.run.checkpoint import CheckpointError
    from oc_jax.run.folders import RunDirError
    from oc_jax.run.preflight import InputError
    from oc_jax.run.sweep import SweepError

    return (cfg.ConfigError, UnknownEnvError, HostEnvError, RunDirError, CheckpointError, SweepError,
            EvalError, InputError)


def _train(args) -> dict:
    from oc_jax.run.preflight import preflight

    note = None
    if args.resume:
        if args.config or args.set or args.seeds is not None or args.out or args.devices:
            raise cfg.ConfigError("--resume takes the run folder's own config.yaml: drop "
                                  "--config/--set/--seeds/--devices/--out")
        from oc_jax.run.checkpoint import CheckpointError

        if not (Path(args.resume) / "config.yaml").is_file():
            raise CheckpointError(f"'{args.resume}' is not a run folder (no config.yaml)")
        config = cfg.load(Path(args.resume) / "config.yaml")
    else:
        overrides = cfg.parse_overrides(args.set)
        if args.seeds is not None:
            overrides["num_seeds"] = args.seeds
        if args.devices is not None:
            overrides["devices"] = args.devices
        requested = cfg.load_dict(args.config, overrides)
        config = cfg.from_dict(requested)
        note = cfg.total_steps_note(requested.get("total_steps", cfg.Config.total_steps), config)
    preflight(config, args.resume or args.out, resume=bool(args.resume), overwrite=args.overwrite)
    if note:
        print(f"oc-jax: note: {note}", file=sys.stderr)
    from oc_jax.run.runner import run

    return run(config, args.resume or args.out, overwrite=args.overwrite,
               progress=not args.no_progress, resume=bool(args.resume))


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command in ("envs", "config"):
        try:
            return _reference(args)
        except cfg.ConfigError as e:
            print(f"oc-jax: error: {e}", file=sys.stderr)
            return 2
    from oc_jax.run.loop import Finished, Interrupted, NumericalError

    bad_input = _bad_input()
    try:
        if args.command in ("eval", "plot-options", "render"):
            from oc_jax.report.render import RenderError

            try:
                _check_analysis(args)
                return _analysis_command(args)
            except RenderError as e:
                print(f"oc-jax: error: {e}", file=sys.stderr)
                return 4
        if getattr(args, "distributed", False):  # before anything touches a device
            from oc_jax.run.sharding import initialize_distributed

            initialize_distributed()
        enable_compile_cache(getattr(args, "compile_cache", None))
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "plot":
            return _plot(args)
        summary = _train(args)
    except bad_input as e:
        print(f"oc-jax: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except NumericalError as e:
        print(f"oc-jax: error: {e}", file=sys.stderr)
        return 3
    except Finished as e:
        print(f"oc-jax: {e}")
        return 0
    except Interrupted as e:
        print(f"oc-jax: {e}", file=sys.stderr)
        if e.worker is not None and e.worker.is_alive():
            # an XLA compile is still running in its thread: tearing the interpreter down under it
            # can crash, and nothing of ours is left to flush (the folder was rolled back)
            import os

            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(128 + e.signum)
        return 128 + e.signum
    except KeyboardInterrupt:
        print("oc-jax: interrupted", file=sys.stderr)
        return 130
    if summary.get("process", 0) != 0:  # a worker of a multi-process run: process 0 reports
        print(f"oc-jax: process {summary['process']} done; run folder {summary['out_dir']}")
        return 128 + summary["interrupted"] if "interrupted" in summary else 0
    if "interrupted" in summary:
        print(f"oc-jax: stopped (signal {summary['interrupted']}) after "
              f"{summary['env_steps_per_seed']} env steps per seed; checkpoint saved. Resume with: "
              f"oc-jax train --resume {summary['out_dir']}", file=sys.stderr)
        return 128 + summary["interrupted"]
    print(f"run folder: {summary['out_dir']}")
    print(f"compile {summary['compile_seconds']} s, train {summary['train_seconds']} s, "
          f"{summary['steps_per_second']:.0f} env steps/s ({summary['device']}"
          + (f" and {summary['devices'] - 1} more, mesh {summary['mesh']}" if summary.get("devices", 1) > 1
             else "") + ")")
    print(f"final episode return per seed: {summary['final_return']}")
    print(f"curve: {summary['out_dir']}/reward_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
