"""Option statistics: what the options do, as pure, jittable functions over an option trace.

Everything here takes a trace with time first, [T, N] (T steps of N envs; an evaluation episode is
N = 1), and returns fixed-shape arrays, so the same code runs inside the jitted training chunk
(`oc_jax.core.train.rollout_metrics`, hence the device and the host drivers log the same keys) and on an
evaluation trace on the host (`oc_jax.report.evaluate`). The statistics, per horizon:

* ``option_usage`` [O]               -- share of steps on which option w was active;
* ``option_duration``                -- mean duration (steps) of the option instances that ended in
                                        the trace (by termination or episode end); an option still
                                        running at the end of the trace is not counted (censored);
* ``option_duration_by_option`` [O]  -- the same per option (NaN for an option that never ended);
* ``option_duration_hist`` [O, B]    -- counts of ended instances per duration bin
                                        (`DURATION_BIN_EDGES`: fixed power-of-two bins, so shapes
                                        never change);
* ``option_beta`` [O]                -- termination probability by option: mean beta_w(s_{t+1}) on
                                        arrival at a non-final s_{t+1} while w was active;
* ``switch_rate``                    -- share of within-episode steps after which the active option
                                        changed (a termination may re-pick the same option, so
                                        switch_rate <= termination_rate);
* ``option_entropy``                 -- mean entropy (nats) of the policy over options
                                        pi_Omega(.|s_{t+1}) at non-final arrivals;
* ``option_collapse``                -- 1.0 if one option took > 95 % of the steps or the mean
                                        duration is <= 1.5 steps (options became primitive
                                        actions); always 0.0 with one option.

With config `diagnostics` on, `option_diagnostics` adds the collapse diagnostics (keys ``diag/...``):

* ``diag/beta_by_region`` [O, R]    -- mean beta_w(s_{t+1}) of *every* option w (active or not) at
                                       non-final arrivals, split into R = `NUM_REGIONS` value regions;
* ``diag/usage_by_region`` [O, R]   -- share of those arrivals made while w was active, per region;
* ``diag/region_edges`` [R - 1]     -- the region boundaries: the terciles, within this horizon, of
                                       V_Omega(s_{t+1}) = sum_w pi_Omega(w|s') Q_Omega(s', w) (low /
                                       middle / high value; a cheap, task-agnostic partition of the
                                       visited states that moves with the critic);
* ``diag/nongreedy_rate``           -- share of within-episode re-choices (w_t terminated at a
                                       non-final s_{t+1}) whose new option w_{t+1} is not
                                       argmax_w Q_Omega(s_{t+1}, w) (epsilon-greedy: about
                                       epsilon (k - 1) / k; softmax / interest: what they pick);
* ``diag/q_gap``                    -- mean over non-final arrivals of the gap between the best and
                                       the second-best active option's Q_Omega(s_{t+1}, .) (NaN with
                                       one option);
* ``diag/q_by_option`` [O]          -- mean Q_Omega(s_{t+1}, w) per option at those arrivals.

The learner adds the per-option advantage scale (`oc_jax.core.learner.advantage_diagnostics`).

Empty means are NaN (e.g. no option ended in the trace). With a padded option axis (config
`max_options`) the [O] statistics are max_options wide, inactive options reading 0 (usage, histogram)
or NaN (means); `cut_options` cuts them back to a run's own k (`PER_OPTION_KEYS`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# Duration bins: [1], [2], [3, 4], [5, 8], ..., [513, 1024], [1025, inf). Bin b holds durations d with
# DURATION_BIN_EDGES[b] <= d < DURATION_BIN_EDGES[b + 1] (the last bin is open).
DURATION_BIN_EDGES = (1, 2, 3, 5, 9, 17, 33, 65, 129, 257, 513, 1025)
NUM_DURATION_BINS = len(DURATION_BIN_EDGES)
COLLAPSE_USAGE = 0.95  # one option on more than this share of steps
COLLAPSE_DURATION = 1.5  # mean option duration at or below this many steps
NUM_REGIONS = 3  # value terciles of the diagnostics
PER_OPTION_KEYS = ("option_usage", "option_duration_by_option", "option_duration_hist", "option_beta",
                   "diag/beta_by_region", "diag/usage_by_region", "diag/q_by_option",
                   "diag/adv_mean_by_option", "diag/adv_abs_by_option", "diag/adv_std_by_option",
                   "diag/term_adv_by_option", "diag/sample_share_by_option")


def cut_options(metrics: dict, k: int, axis: int = 0) -> dict:
    """The [O] statistics (`PER_OPTION_KEYS`, option axis `axis`) cut to the first k options."""
    return {n: (np.take(np.asarray(v), np.arange(k), axis=axis) if n in PER_OPTION_KEYS else v)
            for n, v in metrics.items()}


def duration_bin_labels() -> list[str]:
    """Human-readable labels of the duration bins ("1", "2", "3-4", ..., ">=1025")."""
    e = DURATION_BIN_EDGES
    labels = [str(lo) if hi - lo == 1 else f"{lo}-{hi - 1}" for lo, hi in zip(e[:-1], e[1:])]
    return labels + [f">={e[-1]}"]


def masked_mean(x: jax.Array, mask: jax.Array, axis=None) -> jax.Array:
    """Mean of x where mask, over `axis` (NaN where the mask is empty)."""
    m = mask.astype(jnp.float32)
    n = m.sum(axis)
    return jnp.where(n > 0, (x * m).sum(axis) / jnp.maximum(n, 1.0), jnp.nan)


def duration_bin(duration: jax.Array) -> jax.Array:
    """Bin index of each duration (int [...]); durations < 1 go to bin 0 (never logged)."""
    edges = jnp.asarray(DURATION_BIN_EDGES)
    return jnp.clip(jnp.searchsorted(edges, duration, side="right") - 1, 0, NUM_DURATION_BINS - 1)


def entropy(probs: jax.Array) -> jax.Array:
    """Entropy in nats over the last axis (0 log 0 = 0): [..., O] -> [...]."""
    return -jnp.sum(jnp.where(probs > 0, probs * jnp.log(jnp.where(probs > 0, probs, 1.0)), 0.0),
                    axis=-1)


def option_stats(option: jax.Array, option_ended: jax.Array, option_duration: jax.Array,
                 option_terminated: jax.Array, done: jax.Array, next_beta: jax.Array,
                 option_probs: jax.Array, option_width: int,
                 valid: jax.Array | None = None,
                 num_options: jax.Array | None = None) -> dict[str, jax.Array]:
    """The option statistics of one trace (see the module docstring for each key).

    option [T, N] int: w_t, active at s_t.
    option_ended [T, N] bool: w_t ended at s_{t+1} (sampled termination or episode end).
    option_duration [T, N] int: steps w_t had run including step t (read where option_ended).
    option_terminated [T, N] bool: sampled termination of w_t at a non-final s_{t+1}.
    done [T, N] bool: the episode ended at s_{t+1} (terminated or truncated).
    next_beta [T, N, O]: beta_.(s_{t+1});  option_probs [T, N, O]: pi_Omega(.|s_{t+1}).
    valid [T, N] bool (default all): steps that belong to the trace (evaluation episodes padded
    after their end). num_options (traced, padded option axis): how many options are in play
    (default option_width). Returns a dict of scalars, [O] and [O, B] arrays.
    """
    valid = jnp.ones(option.shape, bool) if valid is None else jnp.asarray(valid, bool)
    onehot = jax.nn.one_hot(option, option_width, dtype=jnp.float32)  # [T, N, O]
    vf = valid.astype(jnp.float32)
    n_valid = jnp.maximum(vf.sum(), 1.0)
    usage = (onehot * vf[..., None]).sum((0, 1)) / n_valid
    ended = option_ended & valid
    dur = option_duration.astype(jnp.float32)
    ended_by = onehot * ended[..., None]  # [T, N, O]
    n_ended_by = ended_by.sum((0, 1))
    dur_by = jnp.where(n_ended_by > 0, (ended_by * dur[..., None]).sum((0, 1))
                       / jnp.maximum(n_ended_by, 1.0), jnp.nan)
    bins = jax.nn.one_hot(duration_bin(option_duration), NUM_DURATION_BINS, dtype=jnp.int32)
    hist = jnp.einsum("tno,tnb->ob", ended_by.astype(jnp.int32), bins)  # [O, B]
    live = valid & ~done  # arrivals at non-final states: beta and pi_Omega act there
    active_beta = jnp.sum(next_beta * onehot, axis=-1)  # beta_{w_t}(s_{t+1}) [T, N]
    beta_by = masked_mean(active_beta[..., None] * onehot, (onehot * live[..., None]) > 0,
                          axis=(0, 1))
    # switch: w_{t+1} != w_t within an episode (both steps in the trace)
    cont = live[:-1] & valid[1:]
    switched = option[1:] != option[:-1]
    mean_dur = masked_mean(dur, ended)
    n_opt = option_width if num_options is None else num_options
    collapse = (n_opt > 1) & ((jnp.max(usage) > COLLAPSE_USAGE)
                                    | (mean_dur <= COLLAPSE_DURATION))
    return {
        "option_usage": usage,
        "option_duration": mean_dur,
        "option_duration_by_option": dur_by,
        "option_duration_hist": hist,
        "option_beta": beta_by,
        "termination_rate": masked_mean(option_terminated.astype(jnp.float32), live),
        "switch_rate": masked_mean(switched.astype(jnp.float32), cont),
        "option_entropy": masked_mean(entropy(option_probs), live),
        "option_collapse": collapse.astype(jnp.float32),
    }


def option_diagnostics(option: jax.Array, next_option: jax.Array, option_terminated: jax.Array,
                       done: jax.Array, next_q: jax.Array, next_beta: jax.Array,
                       option_probs: jax.Array, option_width: int,
                       active: jax.Array | None = None) -> dict[str, jax.Array]:
    """The collapse diagnostics of one horizon (module docstring, ``diag/...``).

    option [T, N]: w_t; next_option [T, N]: w_{t+1} (the option the actor carries into step t+1),
    or [T - 1, N] (w_1 .. w_{T-1}: the re-choice after the last step is then not counted);
    option_terminated [T, N] bool: w_t terminated at a non-final s_{t+1}; done [T, N] bool;
    next_q, next_beta, option_probs [T, N, O]: Q_Omega, beta and pi_Omega at s_{t+1};
    active [O] bool (padded option axis; None: all options).
    """
    on = jnp.ones((option_width,), bool) if active is None else active
    if next_option.shape[0] == option.shape[0] - 1:
        next_option = jnp.concatenate([next_option, option[-1:]])
        option_terminated = jnp.asarray(option_terminated).at[-1].set(False)
    live = ~done
    v = jnp.sum(option_probs * next_q, axis=-1)  # V_Omega(s') [T, N]
    vl = jnp.where(live, v, jnp.nan).ravel()
    edges = jnp.nanquantile(vl, jnp.arange(1, NUM_REGIONS) / NUM_REGIONS)  # [R - 1]
    region = jnp.searchsorted(edges, v, side="right")  # [T, N] in 0 .. R-1
    in_region = (region[..., None] == jnp.arange(NUM_REGIONS)) & live[..., None]  # [T, N, R]
    onehot = jax.nn.one_hot(option, option_width, dtype=jnp.float32)  # [T, N, O]
    mask = jnp.broadcast_to(in_region[..., None, :], next_beta.shape + (NUM_REGIONS,))
    beta_reg = masked_mean(next_beta[..., None], mask, axis=(0, 1))  # [O, R]
    usage_reg = masked_mean(onehot[..., None], mask, axis=(0, 1))  # [O, R]
    q_masked = jnp.where(on, next_q, -jnp.inf)
    greedy = jnp.argmax(q_masked, axis=-1)
    nongreedy = masked_mean((next_option != greedy).astype(jnp.float32), option_terminated)
    top = jnp.max(q_masked, axis=-1)
    second = jnp.max(jnp.where(jax.nn.one_hot(greedy, option_width, dtype=bool), -jnp.inf, q_masked),
                     axis=-1)
    gap = masked_mean(jnp.where(jnp.isfinite(second), top - second, 0.0), live)
    gap = jnp.where(on.sum() > 1, gap, jnp.nan)
    nan_off = lambda x: jnp.where(on.reshape(on.shape + (1,) * (x.ndim - 1)), x, jnp.nan)  # noqa: E731
    return {
        "diag/beta_by_region": nan_off(beta_reg),
        "diag/usage_by_region": nan_off(usage_reg),
        "diag/region_edges": edges,
        "diag/nongreedy_rate": nongreedy,
        "diag/q_gap": gap,
        "diag/q_by_option": nan_off(masked_mean(next_q, jnp.broadcast_to(live[..., None], next_q.shape),
                                                axis=(0, 1))),
    }


def option_segments(option: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of one option in a 1-D trace (host-side, for plots): -> [(start, stop, option)], stop
    exclusive. A termination that re-picks the same option stays in one run."""
    option = np.asarray(option)
    if option.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(option) != 0) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [option.size]])
    return [(int(a), int(b), int(option[a])) for a, b in zip(starts, stops)]
