"""Option statistics (oc_jax/core/analysis.py) against values computed by hand on a synthetic trace."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.core.analysis import (
    DURATION_BIN_EDGES,
    NUM_DURATION_BINS,
    duration_bin,
    duration_bin_labels,
    option_segments,
    option_stats,
)
from oc_jax.core.rollout import StepLog, Transition
from oc_jax.core.train import rollout_metrics
from oc_jax.run.metrics import metric_rows

T, N, O = 8, 2, 2


def synthetic_trace():
    """Two envs, eight steps, two options.

    env 0: options 0 0 0 1 1 | 0 0 0 -- option 0 terminates at t=2 (3 steps), option 1 ends with the
           episode at t=4 (2 steps), the new episode's option 0 is still running at the end.
    env 1: option 1 throughout; it terminates at t=0 (1 step) and at t=3 (3 steps), re-picked each time.
    """
    option = np.array([[0, 0, 0, 1, 1, 0, 0, 0], [1] * 8]).T
    duration = np.array([[1, 2, 3, 1, 2, 1, 2, 3], [1, 1, 2, 3, 1, 2, 3, 4]]).T
    terminated = np.zeros((T, N), bool)
    terminated[2, 0] = terminated[0, 1] = terminated[3, 1] = True
    done = np.zeros((T, N), bool)
    done[4, 0] = True
    ended = terminated | done
    beta = np.zeros((T, N, O), np.float32)
    beta[:, :, 0] = 0.1 * (np.arange(T)[:, None] + 1)  # beta_0(s_{t+1}) = 0.1 (t + 1)
    beta[:, :, 1] = 0.5
    probs = np.zeros((T, N, O), np.float32)
    probs[:, 0] = [0.9, 0.1]
    probs[:, 1] = [0.5, 0.5]
    return dict(option=option, option_ended=ended, option_duration=duration,
                option_terminated=terminated, done=done, next_beta=beta, option_probs=probs)


def test_option_stats_match_hand_computed_values():
    s = jax.tree.map(np.asarray, option_stats(**synthetic_trace(), option_width=O))
    np.testing.assert_allclose(s["option_usage"], [6 / 16, 10 / 16])
    # ended instances: (opt 0, 3 steps), (opt 1, 2), (opt 1, 1), (opt 1, 3); env 0's last one censored
    np.testing.assert_allclose(s["option_duration"], (3 + 2 + 1 + 3) / 4)
    np.testing.assert_allclose(s["option_duration_by_option"], [3.0, 2.0])
    hist = np.zeros((O, NUM_DURATION_BINS), int)
    hist[0, 2] = 1  # 3 steps -> bin [3, 4]
    hist[1, [0, 1, 2]] = 1  # 1, 2, 3 steps
    np.testing.assert_array_equal(s["option_duration_hist"], hist)
    # beta of the active option at non-final arrivals: option 0 at t = 0,1,2,5,6,7 of env 0
    np.testing.assert_allclose(s["option_beta"], [0.1 * (1 + 2 + 3 + 6 + 7 + 8) / 6, 0.5], rtol=1e-6)
    np.testing.assert_allclose(s["termination_rate"], 3 / 15)  # 3 terminations, 15 non-final steps
    # within-episode pairs: env 0 has 6 (the pair across its episode end is excluded), env 1 has 7;
    # one switch (env 0, 0 -> 1 after t=2); env 1's re-picks of option 1 are not switches
    np.testing.assert_allclose(s["switch_rate"], 1 / 13)
    h0 = -(0.9 * math.log(0.9) + 0.1 * math.log(0.1))
    np.testing.assert_allclose(s["option_entropy"], (7 * h0 + 8 * math.log(2)) / 15, rtol=1e-6)
    assert s["option_collapse"] == 0.0


def test_collapse_indicator():
    tr = synthetic_trace()
    one_option = {**tr, "option": np.zeros((T, N), int)}
    assert option_stats(**one_option, option_width=O)["option_collapse"] == 1.0  # 100 % on option 0
    primitive = {**tr, "option_ended": np.ones((T, N), bool), "option_duration": np.ones((T, N), int)}
    assert option_stats(**primitive, option_width=O)["option_collapse"] == 1.0  # every option 1 step
    assert option_stats(**one_option, option_width=1)["option_collapse"] == 0.0  # undefined for 1


def test_valid_mask_equals_the_unpadded_trace():
    tr = synthetic_trace()
    padded = {k: np.concatenate([v, v[:3]], axis=0) for k, v in tr.items()}
    valid = np.arange(T + 3)[:, None].repeat(N, 1) < T
    a = option_stats(**tr, option_width=O)
    b = option_stats(**padded, option_width=O, valid=valid)
    for k in a:
        np.testing.assert_allclose(np.asarray(a[k]), np.asarray(b[k]), rtol=1e-6, err_msg=k)


def test_empty_means_are_nan_and_shapes_fixed_under_jit():
    tr = synthetic_trace()
    none_ended = {**tr, "option_ended": np.zeros((T, N), bool)}
    s = jax.jit(lambda d: option_stats(**d, option_width=O))(none_ended)
    assert np.isnan(s["option_duration"]) and np.all(np.isnan(s["option_duration_by_option"]))
    assert s["option_duration_hist"].shape == (O, NUM_DURATION_BINS) and s["option_duration_hist"].sum() == 0


def test_duration_bins():
    d = np.array([1, 2, 3, 4, 5, 8, 9, 1024, 1025, 5000])
    np.testing.assert_array_equal(duration_bin(d), [0, 1, 2, 2, 3, 3, 4, 10, 11, 11])
    labels = duration_bin_labels()
    assert len(labels) == NUM_DURATION_BINS == len(DURATION_BIN_EDGES)
    assert labels[:4] == ["1", "2", "3-4", "5-8"] and labels[-1] == ">=1025"


def test_option_segments():
    assert option_segments(np.array([0, 0, 1, 1, 1, 0])) == [(0, 2, 0), (2, 5, 1), (5, 6, 0)]
    assert option_segments(np.array([], int)) == []


def test_rollout_metrics_logs_option_stats_and_rows_hold_vectors():
    """rollout_metrics (device and host paths) logs the option statistics; metric_rows writes the
    [O] and [O, B] arrays as (nested) JSON lists."""
    tr = synthetic_trace()
    D, A = 3, 1
    transition = Transition(
        obs=jnp.zeros((T, N, D)), option=jnp.asarray(tr["option"], jnp.int32),
        action=jnp.zeros((T, N, A)), log_prob=jnp.zeros((T, N)), reward=jnp.ones((T, N)),
        terminated=jnp.asarray(tr["done"]), truncated=jnp.zeros((T, N), bool),
        next_obs=jnp.zeros((T, N, D)), next_q=jnp.zeros((T, N, O)),
        next_beta=jnp.asarray(tr["next_beta"]), option_terminated=jnp.asarray(tr["option_terminated"]))
    log = StepLog(done=jnp.asarray(tr["done"]), episode_return=jnp.full((T, N), 5.0),
                  episode_length=jnp.full((T, N), 5, jnp.int32),
                  option_ended=jnp.asarray(tr["option_ended"]),
                  option_duration=jnp.asarray(tr["option_duration"], jnp.int32))
    probs = jnp.asarray(tr["option_probs"])
    m = jax.jit(rollout_metrics, static_argnums=2)(transition, log, O, probs)
    ref = option_stats(**tr, option_width=O)
    for k, v in ref.items():
        np.testing.assert_allclose(np.asarray(m[k]), np.asarray(v), rtol=1e-6, err_msg=k)
    assert float(m["episode_return"]) == 5.0
    rows = metric_rows({k: np.asarray(v)[None, None] for k, v in {**m, "env_steps": 64}.items()}, [7])
    row = json.loads(json.dumps(rows[0]))
    assert row["seed"] == 7 and len(row["option_usage"]) == O
    assert np.array(row["option_duration_hist"]).shape == (O, NUM_DURATION_BINS)


@pytest.mark.parametrize("num_options", [1, 3])
def test_usage_sums_to_one(num_options):
    rng = np.random.default_rng(0)
    tr = synthetic_trace()
    tr["option"] = rng.integers(0, num_options, (T, N))
    tr["next_beta"] = rng.uniform(size=(T, N, num_options)).astype(np.float32)
    tr["option_probs"] = np.full((T, N, num_options), 1.0 / num_options, np.float32)
    s = option_stats(**tr, option_width=num_options)
    np.testing.assert_allclose(float(np.sum(s["option_usage"])), 1.0, rtol=1e-6)
    np.testing.assert_allclose(s["option_entropy"], math.log(num_options), atol=1e-6)
