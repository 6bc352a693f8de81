"""Command line: argument parsing and the signal handling of the first instruction. Bad input exits 2
with one line on stderr, no traceback.

    oc-jax train [--config PATH] [--seeds N] [--devices N|all] [--set KEY=VALUE ...] [--out DIR]
                 [--overwrite] [--distributed]
    oc-jax train --resume RUN_DIR [--distributed]
    oc-jax sweep [SPEC.yaml] [--config PATH] [--set K=V ...] [--options 1 2 4] [--seeds N]
                 [--grid lr=1e-4,3e-4 ...] [--out DIR] [--only K=V ...] [--overwrite]
    oc-jax sweep --resume SWEEP_DIR [--only K=V ...]
    oc-jax plot RUN_OR_SWEEP_DIR ... [--out PNG] [--bin 5000] [--title TEXT] [--overwrite]
    oc-jax eval RUN_DIR [--episodes N] [--deterministic] [--seed S] [--agent SEED] [--env ENV] [--out DIR]
                [--physics P] [--overwrite]
    oc-jax plot-options RUN_DIR [--eval DIR] [--episode K]
    oc-jax render RUN_DIR [--eval DIR] [--episode K] [--out FILE.gif|.mp4] [--fps F] [--size W H]
                  [--overwrite]
    oc-jax envs                     the device envs (sizes), how to name host envs, built-in configs
    oc-jax config [--config C] [--set K=V ...]   every key: value, kind, allowed values

`main` installs the SIGINT/SIGTERM handling (oc_jax/run/signals.py) before anything else, then
imports the commands (oc_jax/commands.py: jax, orbax, matplotlib), so a signal at any moment,
during those imports included, exits 128 + signal with no traceback. This module imports only the
standard library for that reason. Every argument is checked before anything is written or compiled
(oc_jax/run/preflight.py): a bad one is one line on stderr and exit status 2, with no file created
or changed.

Exit status (oc_jax/boundary.py turns every end into one): 0 done (or stdout's reader left), 1 an
internal error (one line naming where, and the file with the traceback), 2 bad input (config, env,
run folder, checkpoint, an OSError, out of memory), 3 numerical fault,
4 no headless OpenGL for `render` (the message says how to get one), 128+signal after SIGINT/SIGTERM
(a checkpoint was written first, or, before the first one, the run folder was rolled back).
`train --resume` on a finished run prints one line and exits 0, changing nothing.
"""

from __future__ import annotations

import argparse
import os
import sys

from oc_jax.boundary import run_main

CACHE_ENV = "OC_JAX_COMPILE_CACHE"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), as every other bad input."""

    def error(self, message: str):
        self.exit(2, f"oc-jax: error: {self.prog}: {message} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        """As argparse, and an empty value given to any argument (`--out ''`, a path, a name, one of
        `--set`'s items) is an error naming it: the commands read an empty string as "not given"."""
        ns, rest = super().parse_known_args(args, namespace)
        for a in self._actions:
            v = getattr(ns, a.dest, None)
            if v != a.default and (v == "" or (isinstance(v, list) and "" in v)):
                name = a.option_strings[-1] if a.option_strings else (a.metavar or a.dest)
                self.error(f"argument {name}: an empty value (give a non-empty one, or leave it out)")
        return ns, rest


def parser() -> argparse.ArgumentParser:
    """The `oc-jax` argument parser: one subcommand each, one-line errors (exit 2)."""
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
    pl.add_argument("--overwrite", action="store_true",
                    help="replace an existing --out written by oc-jax (a file of yours never is)")
    e = sub.add_parser("eval", help="evaluate a trained run: returns and per-step option traces")
    e.add_argument("run_dir", metavar="RUN_DIR")
    e.add_argument("--episodes", type=int, default=10, help="episodes, played in parallel (10)")
    e.add_argument("--deterministic", action="store_true",
                   help="mean action and greedy option choice (terminations still sampled)")
    e.add_argument("--seed", type=int, default=0, help="evaluation RNG seed (0)")
    e.add_argument("--agent", type=int, help="which training seed's agent (default: the first)")
    e.add_argument("--env", help="evaluate in this env instead of the trained one (same observation and "
                                 "action sizes), e.g. a quadx_waypoints run in pyflyt:QuadX-Waypoints-v4")
    e.add_argument("--physics", metavar="P",
                   help="auto, native or mjx: the engine to evaluate on (default: the run's; auto "
                        "with --env), e.g. a run trained on the C engine evaluated on MJX")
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
            q.add_argument("--overwrite", action="store_true",
                           help="replace an existing --out written by oc-jax (a file of yours never is)")
    sub.add_parser("envs", help="list the device envs, how to name host envs, and the built-in configs")
    c = sub.add_parser("config", help="print every config key: value, kind (static/traced/host), allowed")
    c.add_argument("--config", help="YAML config or built-in name (default: the built-in defaults)")
    c.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", action="extend",
                   help="override config keys")
    return p


def main(argv: list[str] | None = None) -> int:
    """`oc-jax ...` -> exit status, inside the error boundary (oc_jax/boundary.py: signals first, then
    one line and a status for every end). Called with `argv` (in-process, e.g. tests), the signal
    handlers in place before are put back on return; the `oc-jax` script keeps ours to its exit."""

    def command() -> int:
        args = parser().parse_args(argv)
        # The one function-local import of the CLI: jax, orbax and matplotlib load only after the
        # signal handling is in place (a Ctrl-C during these imports exits 130, no traceback).
        from oc_jax import commands  # start-up: jax and the commands load after the arguments parse

        return commands.dispatch(args)

    return run_main(command, "oc-jax", argv)


if __name__ == "__main__":
    sys.exit(main())
