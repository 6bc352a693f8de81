"""Parameter edits for deterministic evaluation: the mean action and the greedy option.

`deterministic_params(params)` is the same agent with every policy log-std at -inf (`act` then
returns the mean action exactly) and, for a learned softmax policy over options, its logits scaled
by 1e6 (the categorical sample is the argmax). The epsilon-greedy choice needs no edit: evaluation
sets epsilon = 0 (oc_jax/report/evaluate.py).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from oc_jax.report.agent import EvalError, key_name

GREEDY_LOGIT_SCALE = 1e6


def _scale_leaves(params: dict, match: Callable[[tuple], bool],
                  value: Callable[[jax.Array], jax.Array]) -> tuple[dict, int]:
    n = [0]

    def f(path, x):
        if match(path):
            n[0] += 1
            return value(x)
        return x

    return jax.tree_util.tree_map_with_path(f, params), n[0]


def with_zero_std(params: dict) -> dict:
    """The same parameters with every policy log-std at -inf: `act` then returns the mean action
    exactly (sigma = 0; its log-prob is NaN and unused)."""
    out, n = _scale_leaves(params, lambda path: any(key_name(k) == "log_std" for k in path),
                           lambda x: jnp.full_like(x, -jnp.inf))
    if n == 0:
        raise EvalError("deterministic evaluation: the policy parameters have no 'log_std'")
    return out


def with_greedy_selector(params: dict) -> dict:
    """The learned softmax policy over options at temperature ~0: the selector's output layer
    (kernel and bias) times 1e6, so its logits are scaled by 1e6 and `choose_option`'s categorical
    sample is the argmax (up to logit gaps below ~1e-5). No-op without a selector."""
    if "selector" not in params:
        return params
    sel = params["selector"]
    mlp = dict(sel["params"]["logits"])  # the selector MLP: Dense_0 .. Dense_<len(hidden_sizes)>
    last = max(mlp, key=lambda n: int(n.split("_")[-1]))
    mlp[last] = jax.tree.map(lambda x: x * GREEDY_LOGIT_SCALE, mlp[last])
    return {**params, "selector": {**sel, "params": {**sel["params"], "logits": mlp}}}


def deterministic_params(params: dict) -> dict:
    """Mean action and greedy option choice (see `with_zero_std`, `with_greedy_selector`)."""
    return with_greedy_selector(with_zero_std(params))
