"""The commands behind `oc-jax` (oc_jax/cli.py parses; this module runs): each checks its arguments
(oc_jax/run/preflight.py; eval / plot-options / render in `check_analysis`, each rule by the report
module that owns it), runs the shell (oc_jax/run) and draws or tables the results
(oc_jax/report). Bad input raises the project's input errors, which the error boundary
(oc_jax/boundary.py) turns into one line and exit 2; the loop's outcomes are turned here: 3 numerical
fault, 4 no headless OpenGL for `render`, 128 + signal after SIGINT/SIGTERM, 0 done.

Function-local imports here are for start-up time only: `oc-jax config`, `oc-jax envs` and every
exit-2 check load jax and the config (a few seconds) but not the trainer's modules
(oc_jax.run.loop / runner / sweep: brax's normaliser, orbax), matplotlib (oc_jax.report.plots,
oc_jax.report.sweeps) or the evaluator (oc_jax.report.evaluate / render), which a command imports
when it gets to them (eval, plot-options and render: for their checks, which those modules own).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from oc_jax.boundary import errors, no_space
from oc_jax.core import config as cfg
from oc_jax.envs.registry import check_config
from oc_jax.run import preflight
from oc_jax.run.checkpoint import CKPT_DIR
from oc_jax.run.folders import CONFIG_FILE, EVAL_DIR, PLOT_DIR, SWEEP_FILE, RunDirError, out_of_space
from oc_jax.run.metrics import has_metrics

CACHE_ENV = "OC_JAX_COMPILE_CACHE"
CONTRADICTION = ("--resume and --overwrite contradict each other: --resume {d} continues the folder "
                 "in place, --overwrite replaces it (oc-jax {what} --out {d} --overwrite); pass one")


def enable_compile_cache(path: str | None) -> None:
    """Turn on JAX's persistent compilation cache in `path` (every program, however fast it
    compiled); None: off. An unusable folder is a ConfigError naming the flag."""
    if not path:
        return
    import jax  # start-up: jax loads only for the commands that compute

    p = os.path.abspath(path)
    if (os.path.exists(p) and not os.path.isdir(p)) or not os.access(
            p if os.path.isdir(p) else os.path.dirname(p) or ".", os.W_OK):
        raise cfg.ConfigError(f"--compile-cache / ${CACHE_ENV}: must be a writable folder (got {path!r})")
    jax.config.update("jax_compilation_cache_dir", p)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def reference(args: argparse.Namespace) -> int:
    """envs / config: listings generated from the registry and the config module."""
    from oc_jax.report import reference as ref  # start-up: only these two commands need it

    if args.command == "envs":
        print(ref.envs_text())
        return 0
    config = check_config(cfg.load(args.config, cfg.parse_overrides(args.set)))
    print(ref.config_text(config, args.config))
    return 0


def sweep(args: argparse.Namespace) -> int:
    from oc_jax.report import sweeps as sweep_report  # start-up: matplotlib
    from oc_jax.run import sweep as sw  # start-up: the trainer
    from oc_jax.run import sweep_folder, sweep_spec  # start-up: the sweep spec reads configs
    from oc_jax.run.loop import Interrupted  # start-up: the trainer

    if args.compile_workers is not None:
        preflight.check_count(args.compile_workers, "--compile-workers", 0, 64)
    if args.resume and args.overwrite:
        raise cfg.ConfigError(CONTRADICTION.format(what="sweep", d="SWEEP_DIR"))
    if args.resume:
        if args.spec or args.config or args.set or args.options or args.seeds or args.grid or args.out:
            raise cfg.ConfigError("--resume takes the sweep folder's own sweep.yaml: drop the spec, "
                                  "--config/--set/--options/--seeds/--grid/--out")
        spec, out = None, args.resume
        checked = sweep_folder.read_spec(out)
        if not os.access(out, os.W_OK | os.X_OK):
            raise preflight.InputError(f"--resume '{out}': folder is not writable")
    else:
        spec = checked = sweep_spec.make_spec(args.spec, args.config, cfg.parse_overrides(args.set),
                                              args.options, args.seeds, sweep_spec.parse_grid(args.grid))
        out = args.out or f"runs/sweep-{spec.base['env'].replace(':', '_').replace('/', '_')}-" \
                          f"{time.strftime('%Y%m%d-%H%M%S')}"
        preflight.check_new_dir(out, args.overwrite, what="sweep folder")
    chosen = sweep_spec.select(sweep_spec.cells(checked), sweep_spec.parse_only(args.only))
    for env in sorted({c.config.env for c in chosen}):  # each env builds (host envs: one made)
        preflight.check_env(next(c.config for c in chosen if c.config.env == env))
    if spec is not None and spec.note:  # the base config's total_steps was rounded down
        print(f"oc-jax: note: {spec.note}", file=sys.stderr)
    try:
        s = sw.run_sweep(spec, out, resume=bool(args.resume), overwrite=args.overwrite,
                         only=sweep_spec.parse_only(args.only), progress=not args.no_progress,
                         compile_workers=args.compile_workers, pack=not args.no_pack,
                         on_cell_done=sweep_report.write_table)
    except Interrupted as e:
        if (Path(out) / SWEEP_FILE).is_file():
            e.args = (f"{e}; unfinished cells rerun with: oc-jax sweep --resume {out}",)
        raise
    if s["done"]:
        try:
            sweep_report.plot_sweep(s["out_dir"])
        except OSError as e:
            if no_space(e) is None:
                raise
            raise out_of_space(e, f"the sweep's cells are kept; free space, then draw its curves "
                               f"with: oc-jax sweep --resume {s['out_dir']}") from e
    print(f"sweep folder: {s['out_dir']}  ({s['cells']} cells: {s['done']} done, {s['failed']} failed, "
          f"{s['pending']} pending; this call ran {s['ran']}, skipped {s['skipped']} finished, "
          f"{s['wall_seconds']} s)")
    if s.get("finished"):
        print(f"oc-jax: stopped (signal {s['interrupted']}) as the sweep finished; it is complete "
              f"(sweep folder {s['out_dir']})", file=sys.stderr)
        return 128 + s["interrupted"]
    if s["interrupted"] is not None:
        print(f"oc-jax: stopped (signal {s['interrupted']}); unfinished cells rerun with: "
              f"oc-jax sweep --resume {s['out_dir']}", file=sys.stderr)
        return 128 + s["interrupted"]
    if s["done"]:
        print(f"table: {s['out_dir']}/cells.csv  curves: {s['out_dir']}/curves.png")
    return 0


def as_text(name: str) -> str:
    """A folder name as matplotlib draws it literally (its `$` are not TeX math delimiters)."""
    return name.replace("$", r"\$")


def check_drawable(text: str, flag: str) -> None:
    """`text` can be drawn as a figure's text (matplotlib's mathtext parses its `$...$` parts):
    else InputError naming `flag`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # start-up: matplotlib, plot only
    from matplotlib.figure import Figure  # start-up: matplotlib, plot only

    if not preflight.is_utf8(text):
        raise preflight.InputError(f"{flag} {text[:80]!r}: not valid UTF-8 text")
    fig = Figure()
    fig.suptitle(text)
    try:
        FigureCanvasAgg(fig).draw()
    except (ValueError, TypeError, UnicodeError, RuntimeError) as e:
        first = " ".join(str(e).split("\n")[0].split())[:120]
        raise preflight.InputError(f"{flag} {text[:80]!r}: matplotlib cannot draw it ({first}); write "
                                   "a literal $ as \\$") from None


def plot(args: argparse.Namespace) -> int:
    from oc_jax.report.plots import plot_curves  # start-up: matplotlib
    from oc_jax.report.sweeps import curves  # start-up: scipy
    from oc_jax.run.metrics import read_metrics  # start-up: with plot_curves

    preflight.check_count(args.bin, "--bin")
    if args.title is not None:
        check_drawable(args.title, "--title")
    for d in args.dirs:
        if not ((Path(d) / SWEEP_FILE).is_file() or has_metrics(d)):
            raise RunDirError(f"'{d}' is neither a run folder (metrics.jsonl) nor a sweep folder "
                              f"({SWEEP_FILE})")
    out = Path(args.out) if args.out else (Path(args.dirs[0]) / "curves.png" if len(args.dirs) == 1
                                           else Path("curves.png"))
    preflight.check_new_file(out, (".png", ".pdf", ".svg"), overwrite=args.overwrite)
    groups: dict = {}
    for d in args.dirs:
        p = Path(d)
        try:
            if (p / SWEEP_FILE).is_file():
                for label, rows in curves(p).items():
                    groups[f"{as_text(p.name)}: {label}" if len(args.dirs) > 1 else label] = rows
            else:
                groups[as_text(p.name)] = read_metrics(p)
        except (OSError, ValueError, KeyError, TypeError) as e:  # ValueError: a corrupt JSON line
            raise RunDirError(f"'{d}': its metrics cannot be read ({type(e).__name__}: "
                              f"{(str(e).splitlines() or [''])[0][:120]})") from None
    if not any(groups.values()):
        raise RunDirError("no finished runs to plot in " + ", ".join(args.dirs))
    plot_curves(groups, out, args.title or ", ".join(as_text(Path(d).name) for d in args.dirs),
                bin_steps=args.bin)
    print(f"curves: {out}")
    return 0


def check_analysis(args: argparse.Namespace) -> None:
    """Pre-flight of eval / plot-options / render: every argument, before anything is written, each
    rule by the module that owns it (the agent's seed: report/agent.py; episodes and the
    evaluation folder: report/evaluate.py; an evaluation's episodes: report/eval_files.py; the
    plots folder: report/plots.py; the drawing: report/render.py; paths, the checkpoint and the
    engine: run/preflight.py).

    `args`: the parsed command line (`command`, `run_dir`; eval: `episodes`, `seed`, `agent`,
    `env`, `physics`, `out`, `overwrite`; plot-options / render: `eval_dir`, `episode`; render:
    `fps`, `size`, `max_frames`, `out`, `overwrite`)."""
    from oc_jax.report import evaluate  # start-up: the evaluator
    from oc_jax.report.agent import seed_index  # start-up: the evaluator
    from oc_jax.report.eval_files import (  # start-up: the evaluator
        check_episode,
        evaluated_env,
        evaluation_episodes,
    )

    run_dir = Path(args.run_dir)
    config = preflight.check_run_dir(run_dir)
    if args.command == "eval":
        evaluate.check_episodes(args.episodes)
        preflight.check_count(args.seed, "--seed", 0, cfg.INT32_MAX)
        seed_index(config, args.agent)
        preflight.check_identity(run_dir, config)
        preflight.check_engine(config, args.env, args.physics)
        evaluate.check_out(args.out or run_dir / EVAL_DIR, args.overwrite)
        return
    check_episode(args.episode)
    eval_dir = Path(args.eval_dir) if args.eval_dir else run_dir / EVAL_DIR
    if args.eval_dir or (eval_dir / "trace.csv").is_file():
        episodes = evaluation_episodes(eval_dir)
    else:  # evaluated first into RUN_DIR/eval
        episodes = evaluate.DEFAULT_EPISODES
        if args.command == "render" or (run_dir / CKPT_DIR).is_dir():
            preflight.check_identity(run_dir, config)
        evaluate.check_out(eval_dir, False, hint="pass --eval for the evaluation to use")
    check_episode(args.episode, episodes)
    if args.command == "plot-options":
        from oc_jax.report.plots import check_plots_folder  # start-up: the option plots

        check_plots_folder(run_dir)
        return
    from oc_jax.report.render import check_render  # start-up: the renderer

    check_render(eval_dir, evaluated_env(eval_dir, config.env), args.episode, args.out, args.fps,
                 tuple(args.size), args.max_frames, args.overwrite)


def analysis(args: argparse.Namespace) -> int:
    """eval / plot-options / render."""
    from oc_jax.report.evaluate import DEFAULT_EPISODES, run_eval  # start-up: the evaluator
    from oc_jax.run.checkpoint import CheckpointError  # start-up: with the evaluator

    check_analysis(args)
    if args.command == "eval":
        s = run_eval(args.run_dir, args.episodes, args.deterministic, args.seed, args.agent,
                     args.out, args.overwrite, args.env, args.physics)
        st = s["option_stats"]
        print(f"eval: {s['episodes']} episode(s) of seed {s['agent_seed']}'s agent "
              f"({'deterministic' if s['deterministic'] else 'stochastic'}, seed {s['seed']}): "
              f"return {s['return_mean']:.1f} +- {s['return_std']:.1f}; option usage "
              f"{[round(u, 3) for u in st['option_usage']]}, mean duration {st['option_duration']}")
        print(f"written to {s['out_dir']}")
        return 0
    eval_dir = Path(args.eval_dir) if args.eval_dir else Path(args.run_dir) / EVAL_DIR
    if not (eval_dir / "trace.csv").is_file():  # no --eval given (check_analysis)
        print(f"no evaluation in {eval_dir}: evaluating {DEFAULT_EPISODES} episodes first (oc-jax "
              "eval)", file=sys.stderr)
        try:
            run_eval(args.run_dir, out=eval_dir)
        except CheckpointError as e:  # e.g. a sweep cell: no checkpoint, training plots only
            if args.command != "plot-options":
                raise
            print(f"oc-jax: cannot evaluate ({e}); plotting the training statistics only",
                  file=sys.stderr)
            eval_dir = None
    if args.command == "plot-options":
        from oc_jax.report.plots import plot_options  # start-up: matplotlib

        try:
            for path in plot_options(args.run_dir, eval_dir, args.episode):
                print(path)
        except OSError as e:
            if no_space(e) is None:
                raise
            raise out_of_space(e, f"each figure in '{Path(args.run_dir) / PLOT_DIR}' is the one "
                               "there before or a whole new one; free space and run the command "
                               "again") from e
        return 0
    from oc_jax.report.render import render_episode  # start-up: mujoco

    print(render_episode(args.run_dir, eval_dir, args.episode, args.out, args.fps,
                         tuple(args.size), args.max_frames, args.overwrite))
    return 0


def train(args: argparse.Namespace) -> dict:
    from oc_jax.report.plots import plot_curve  # start-up: matplotlib
    from oc_jax.run.runner import run  # start-up: the trainer

    note = None
    if args.resume and args.overwrite:
        raise cfg.ConfigError(CONTRADICTION.format(what="train", d="RUN_DIR"))
    if args.resume:
        if args.config or args.set or args.seeds is not None or args.out or args.devices:
            raise cfg.ConfigError("--resume takes the run folder's own config.yaml: drop "
                                  "--config/--set/--seeds/--devices/--out")
        if not (Path(args.resume) / CONFIG_FILE).is_file():
            raise RunDirError(f"'{args.resume}' is not a run folder (no {CONFIG_FILE})")
        config = cfg.load(Path(args.resume) / CONFIG_FILE)
    else:
        overrides = cfg.parse_overrides(args.set)
        if args.seeds is not None:
            overrides["num_seeds"] = args.seeds
        if args.devices is not None:
            overrides["devices"] = args.devices
        requested = cfg.load_dict(args.config, overrides)
        config = cfg.from_dict(requested)
        note = cfg.total_steps_note(requested.get("total_steps", cfg.Config.total_steps), config)
    preflight.preflight(config, args.resume or args.out, resume=bool(args.resume),
                        overwrite=args.overwrite)
    if note:
        print(f"oc-jax: note: {note}", file=sys.stderr)
    return run(config, args.resume or args.out, overwrite=args.overwrite,
               progress=not args.no_progress, resume=bool(args.resume), curve=plot_curve)


def dispatch(args: argparse.Namespace) -> int:
    """Run the parsed command -> exit status (see the module docstring). Bad input, OSErrors and
    anything unexpected propagate to the error boundary (oc_jax/boundary.py), which turns them into
    one line and exit 2 (or 1); the outcomes of the loop and of render are turned here."""
    if args.command in ("envs", "config"):
        return reference(args)
    loop_errors = (("oc_jax.run.loop", "NumericalError"), ("oc_jax.run.loop", "Finished"),
                   ("oc_jax.run.loop", "Interrupted"), ("oc_jax.report.render", "RenderError"))
    try:
        if args.command in ("eval", "plot-options", "render"):
            return analysis(args)
        if getattr(args, "distributed", False):  # before anything touches a device
            from oc_jax.run.sharding import initialize_distributed  # start-up: jax, multi-process runs only

            initialize_distributed()
        enable_compile_cache(getattr(args, "compile_cache", None))
        if args.command == "sweep":
            return sweep(args)
        if args.command == "plot":
            return plot(args)
        summary = train(args)
    except Exception as e:
        if not isinstance(e, errors(loop_errors)):
            raise
        return _loop_exit(e)
    return _report_run(summary)


def _loop_exit(e: BaseException) -> int:
    name = type(e).__name__
    if name == "RenderError":
        print(f"oc-jax: error: {e}", file=sys.stderr)
        return 4
    if name == "NumericalError":
        print(f"oc-jax: error: {e}", file=sys.stderr)
        return 3
    if name == "Finished":
        print(f"oc-jax: {e}")
        return 0
    print(f"oc-jax: {e}", file=sys.stderr)  # Interrupted
    if e.worker is not None and e.worker.is_alive():
        # an XLA compile is still running in its thread: tearing the interpreter down under it
        # can crash, and nothing of ours is left to flush (the folder was rolled back)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(128 + e.signum)
    return 128 + e.signum


def _report_run(summary: dict) -> int:
    if summary.get("process", 0) != 0:  # a worker of a multi-process run: process 0 reports
        print(f"oc-jax: process {summary['process']} done; run folder {summary['out_dir']}")
        return 128 + summary["interrupted"] if "interrupted" in summary else 0
    if summary.get("finished"):
        print(f"oc-jax: stopped (signal {summary['interrupted']}) as the run finished; it is complete "
              f"(run folder {summary['out_dir']})", file=sys.stderr)
        return 128 + summary["interrupted"]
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
