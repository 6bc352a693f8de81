"""The evaluation folder: what `oc-jax eval` writes into `RUN_DIR/eval/`, and reading it back.

`write_eval` writes into a folder that `run_eval` stages (`folders.staged_folder`: a marked
temporary sibling, swapped in whole; an existing folder is replaced only with overwrite, and only if
it is an evaluation folder this project wrote):

* ``returns.csv``  -- episode, return, length;
* ``trace.csv``    -- episode, step, option, beta (beta_{w_t}(s_{t+1})), option_terminated, reward,
                      done, and the env's named state quantities of s_t (`RenderSpec.quantities`);
* ``physics.npz``  -- the env's `physics` of s_t [T, E, ...] (MuJoCo envs: qpos [T, E, nq], qvel
                      [T, E, nv]; brax's ports also body world heights body_z; QuadX: position
                      and the waypoints `targets` [E, K, 3]) and the valid mask [T, E];
* ``eval.json``    -- what was evaluated (agent seed, checkpoint, seed, mode) and the return and
                      option statistics (oc_jax/core/analysis.py) over the evaluation.

`read_trace` reads trace.csv back (plots, render); `evaluated_env`, `evaluation_episodes` and
`check_episode` read eval.json: the env an evaluation ran, its episode count, `--episode` one of
them (plot-options, render).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from oc_jax.core.analysis import option_stats
from oc_jax.core.config import INT32_MAX
from oc_jax.envs.registry import render_spec
from oc_jax.report.agent import EvalError, SavedAgent
from oc_jax.run.folders import open_output, save_npz, write_text
from oc_jax.run.preflight import check_count


class EvalTrace(NamedTuple):
    """numpy arrays [T, E] (T = episode_length steps of E episodes), time first."""

    option: np.ndarray  # int w_t
    beta: np.ndarray  # beta_{w_t}(s_{t+1})
    next_beta: np.ndarray  # [T, E, O]
    option_probs: np.ndarray  # [T, E, O] pi_Omega(.|s_{t+1}) of the acting policy
    option_terminated: np.ndarray  # bool
    option_ended: np.ndarray  # bool
    option_duration: np.ndarray  # int
    reward: np.ndarray  # raw env reward r_t (not the normalised one the learner sees)
    done: np.ndarray  # bool: the episode ended at s_{t+1}
    valid: np.ndarray  # bool: step t belongs to the env's first episode
    episode_return: np.ndarray  # [E]
    episode_length: np.ndarray  # [E]
    physics: dict[str, np.ndarray]  # the env's physics of s_t, e.g. MuJoCo: qpos [T, E, nq], qvel
    #                                 [T, E, nv]; QuadX: position [T, E, 3], targets [E, K, 3]


def trace_stats(trace: EvalTrace) -> dict[str, Any]:
    """The option statistics of oc_jax/core/analysis.py over the evaluation's valid steps."""
    s = option_stats(trace.option, trace.option_ended, trace.option_duration,
                     trace.option_terminated, trace.done, trace.next_beta, trace.option_probs,
                     trace.next_beta.shape[-1], valid=trace.valid)
    return {k: _json(np.asarray(v)) for k, v in s.items()}


def _json(x: np.ndarray) -> Any:
    if x.ndim == 0:
        v = x.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return [_json(v) for v in x]


def state_columns(env_name: str, trace: EvalTrace) -> dict[str, np.ndarray]:
    """The named state quantities of s_t for trace.csv: the env's render spec's `quantities` whose
    physics field the evaluation recorded ({} for envs without any)."""
    spec = render_spec(env_name)
    return {name: trace.physics[field][..., i] for name, field, i in spec.quantities
            if field in trace.physics and field not in spec.per_episode}


def write_eval(agent: SavedAgent, trace: EvalTrace, out: Path, info: dict[str, Any]) -> dict[str, Any]:
    """Write returns.csv, trace.csv, physics.npz (if any) and eval.json into `out` (prepared)."""
    with open_output(out / "returns.csv", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "return", "length"])
        for e, (r, n) in enumerate(zip(trace.episode_return, trace.episode_length)):
            w.writerow([e, f"{float(r):.6g}", int(n)])
    extra = state_columns(agent.config.env, trace)
    with open_output(out / "trace.csv", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "step", "option", "beta", "option_terminated", "reward", "done",
                    *extra])
        for e in range(trace.option.shape[1]):
            for t in np.flatnonzero(trace.valid[:, e]):
                w.writerow([e, int(t), int(trace.option[t, e]), f"{float(trace.beta[t, e]):.6g}",
                            int(trace.option_terminated[t, e]), f"{float(trace.reward[t, e]):.6g}",
                            int(trace.done[t, e]), *(f"{float(v[t, e]):.6g}" for v in extra.values())])
    if trace.physics:
        save_npz(out / "physics.npz", compressed=True, valid=trace.valid, **trace.physics)
    returns = trace.episode_return.astype(float)
    summary = {
        **info, "env": agent.config.env, "num_options": agent.config.num_options,
        "agent_seed": agent.seed, "checkpoint_env_steps": agent.checkpoint.get("env_steps"),
        "episodes": int(returns.size), "return_mean": float(returns.mean()),
        "return_std": float(returns.std()), "returns": [float(r) for r in returns],
        "lengths": [int(n) for n in trace.episode_length], "option_stats": trace_stats(trace),
    }
    write_text(out / "eval.json", json.dumps(summary, indent=2))
    return summary


def read_trace(eval_dir: str | Path) -> dict[str, np.ndarray]:
    """trace.csv -> {column: array [rows]} (for plots)."""
    with open(Path(eval_dir) / "trace.csv") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    out = {k: body[:, i] for i, k in enumerate(header)}
    for k in ("episode", "step", "option", "option_terminated", "done"):
        out[k] = out[k].astype(int)
    return out


def evaluated_env(eval_dir: Path, trained: str) -> str:
    """The env an existing evaluation ran (its eval.json's `env`), else the trained one."""
    try:
        return str(json.loads((Path(eval_dir) / "eval.json").read_text()).get("env") or trained)
    except (OSError, ValueError, AttributeError):
        return trained


def evaluation_episodes(eval_dir: Path) -> int:
    """How many episodes the evaluation in `eval_dir` (`--eval`) holds: its eval.json's count. Else
    EvalError: no evaluation there (no trace.csv), or an eval.json that cannot be read."""
    eval_dir = Path(eval_dir)
    if not (eval_dir / "trace.csv").is_file():
        raise EvalError(f"--eval '{eval_dir}': holds no evaluation (no trace.csv)")
    try:
        return int(json.loads((eval_dir / "eval.json").read_text())["episodes"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise EvalError(f"--eval '{eval_dir}': its eval.json cannot be read ({type(e).__name__})") \
            from None


def check_episode(episode: Any, episodes: int | None = None) -> None:
    """`--episode`: an integer >= 0 and, given the evaluation's `episodes`, one of them; else
    EvalError."""
    check_count(episode, "--episode", 0, INT32_MAX, error=EvalError)
    if episodes is not None and episode >= episodes:
        raise EvalError(f"--episode {episode}: must be in 0..{episodes - 1} (the evaluation's episodes)")
