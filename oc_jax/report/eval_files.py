"""The evaluation folder: what `oc-jax eval` writes into `RUN_DIR/eval/`, and reading it back.

`write_eval` writes into a folder that `run_eval` stages (`folders.staged_folder`: a marked
temporary sibling, swapped in whole; an existing folder is replaced only with overwrite, and only if
it is an evaluation folder this project wrote):

* ``returns.csv``  -- episode, return, length;
* ``trace.csv``    -- episode, step, option, beta (beta_{w_t}(s_{t+1})), option_terminated, reward,
                      done, and per env a few state quantities of s_t (`STATE_QUANTITIES`);
* ``physics.npz``  -- MJX envs: qpos [T, E, nq], qvel [T, E, nv], body world heights body_z
                      [T, E, nbody] of s_t and the valid mask [T, E]; PyFlyt: position, targets;
* ``eval.json``    -- what was evaluated (agent seed, checkpoint, seed, mode) and the return and
                      option statistics (oc_jax/core/analysis.py) over the evaluation.

`read_trace` reads trace.csv back (plots, render).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from oc_jax.core.analysis import option_stats
from oc_jax.report.agent import Agent
from oc_jax.run.folders import open_output, save_npz, write_text

# Named state quantities of s_t written to trace.csv per MJX env: name -> (field, index).
STATE_QUANTITIES: dict[str, dict[str, tuple[str, int]]] = {
    "inverted_pendulum": {"cart_position": ("qpos", 0), "pole_angle": ("qpos", 1)},
    # walker2d: torso_height is the torso body's world z (brax's healthy range is 0.8-2.0 m);
    # qpos[1] (rootz) is relative to its 1.25 m start
    "walker2d": {"torso_x": ("qpos", 0), "torso_height": ("body_z", 1), "torso_angle": ("qpos", 2),
                 "forward_velocity": ("qvel", 0)},
    "pyflyt:": {"x": ("position", 0), "y": ("position", 1), "z": ("position", 2)},  # any PyFlyt env
}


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
    physics: dict[str, np.ndarray]  # MJX: qpos [T, E, nq], qvel [T, E, nv] of s_t; PyFlyt:
    #                                 position [T, E, 3] of s_t, targets [E, K, 3]; else empty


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
    """The named state quantities of s_t for trace.csv ({} for non-MJX envs)."""
    if not trace.physics:
        return {}
    table = STATE_QUANTITIES.get(env_name) or STATE_QUANTITIES.get(env_name.split(":")[0] + ":", {})
    return {name: trace.physics[field][..., i] for name, (field, i) in table.items()
            if field in trace.physics}


def write_eval(agent: Agent, trace: EvalTrace, out: Path, info: dict[str, Any]) -> dict[str, Any]:
    """Write returns.csv, trace.csv, physics.npz (MJX) and eval.json into `out` (already prepared)."""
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
