"""The policy over options at step time: which option runs, and when it ends.

Owns pi_Omega (the paper's epsilon-greedy choice over Q_Omega, or PPOC's learned softmax, either
reweighted by interest functions when they are on) and the termination draw (with an optional floor
on beta, `floored_beta`) on arrival at s_{t+1} (Algorithm 1, lines 4 and 9-14): `choose_option` picks
w ~ pi_Omega(.|s); `after_step` samples whether w_t terminates at s_{t+1} under beta_{w_t}(s_{t+1})
and draws the next option where it did or where the episode ended. `option_probs` gives
pi_Omega(.|s) itself (for V_Omega in the learner and the option statistics). The acting loop
(rollout.py) calls only this module for options; the losses (losses.py) use its probabilities.

Padded option axis (config `max_options`): the functions take `active`, an [O] bool mask of the
options in play (None: all). Inactive options are excluded from the epsilon-greedy argmax and its
uniform draw and from the softmax; random draws equal those of the plain k-option program.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

from oc_jax.core.config import HParams
from oc_jax.core.networks import OptionCriticNets


# --- pi_Omega ------------------------------------------------------------------------------------
def mask_options(x: jax.Array, active: jax.Array | None, fill: float = -jnp.inf) -> jax.Array:
    """x [..., O] with inactive options set to `fill` (x itself when active is None)."""
    return x if active is None else jnp.where(active, x, fill)


def epsilon_greedy_probs(q: jax.Array, epsilon: jax.Array, active: jax.Array | None = None) -> jax.Array:
    """pi_Omega(w|s) for epsilon-greedy over Q_Omega: q [..., O] -> probs [..., O].

    With probability epsilon a uniformly random option (the greedy one included), else the greedy
    one (ties broken to the lowest index, as argmax does); inactive options get probability 0.
    """
    num_options = q.shape[-1]
    greedy = jax.nn.one_hot(jnp.argmax(mask_options(q, active), axis=-1), num_options)
    if active is None:
        return (1.0 - epsilon) * greedy + epsilon / num_options
    return ((1.0 - epsilon) * greedy + epsilon / active.sum()) * active


def option_value(q: jax.Array, probs: jax.Array) -> jax.Array:
    """V_Omega(s) = sum_w pi_Omega(w|s) Q_Omega(s, w): q, probs [..., O] -> [...]."""
    return jnp.sum(probs * q, axis=-1)


def sample_epsilon_greedy(rng: jax.Array, q: jax.Array, epsilon: jax.Array,
                  active: jax.Array | None = None) -> jax.Array:
    """Sample w ~ epsilon-greedy(Q_Omega(s, .)): q [..., O] -> int32 [...]. The uniform draw is
    over the k active options (the same integers as the plain k-option program draws)."""
    k_explore, k_random = jax.random.split(rng)
    n = q.shape[-1] if active is None else active.sum().astype(jnp.int32)
    random = jax.random.randint(k_random, q.shape[:-1], 0, n)
    explore = jax.random.uniform(k_explore, q.shape[:-1]) < epsilon
    return jnp.where(explore, random, jnp.argmax(mask_options(q, active), axis=-1)).astype(jnp.int32)


def sample_softmax(rng: jax.Array, logits: jax.Array, active: jax.Array | None = None) -> jax.Array:
    """Sample w ~ softmax(logits) (the learned policy over options): [..., O] -> int32 [...].

    Padded: the draw of the plain k-option program (categorical over the first k logits, whose
    Gumbel noise has shape [..., k]) for every k, the one with k = active.sum() kept."""
    if active is None:
        return jax.random.categorical(rng, logits, axis=-1).astype(jnp.int32)
    width = logits.shape[-1]
    draws = jnp.stack([jax.random.categorical(rng, logits[..., :k], axis=-1)
                       for k in range(1, width + 1)])  # [O, ...]
    idx = jnp.clip(active.sum().astype(jnp.int32) - 1, 0, width - 1)
    return draws[idx].astype(jnp.int32)


def policy_logits(nets: OptionCriticNets, params: dict, obs: jax.Array, q: jax.Array,
                  epsilon: jax.Array, active: jax.Array | None = None) -> jax.Array | None:
    """Logits of pi_Omega(.|s) when it is a categorical over logits, None for the plain epsilon-greedy
    policy over options: obs [..., D], q [..., O] -> [..., O] (unmasked; callers mask `active`).

    * softmax (PPOC): the selector's logits;
    * with interest functions (Khetarpal et al. 2020, eq. 3: pi_I(w|s) = I_w(s) pi_Omega(w|s) /
      sum_w' I_w'(s) pi_Omega(w'|s)): log pi_Omega + log I_w(s), i.e. the selector's logits (softmax)
      or log epsilon-greedy(Q) (no gradient reaches Q through the argmax) plus log sigmoid(z_w(s)).
    """
    if nets.interest is None:
        return None if nets.selector is None else nets.option_logits(params, obs)
    base = (nets.option_logits(params, obs) if nets.selector is not None
            else jnp.log(jnp.maximum(epsilon_greedy_probs(q, epsilon, active), 1e-30)))
    return base + jax.nn.log_sigmoid(nets.interest_logits(params, obs))


def option_probs(nets: OptionCriticNets, params: dict, obs: jax.Array, q: jax.Array,
                 epsilon: jax.Array, active: jax.Array | None = None) -> jax.Array:
    """pi_Omega(.|s) of the active policy over options (pi_I with interest functions):
    obs [..., D], q [..., O] -> [..., O]."""
    logits = policy_logits(nets, params, obs, q, epsilon, active)
    if logits is None:
        return epsilon_greedy_probs(q, epsilon, active)
    return jax.nn.softmax(mask_options(logits, active), axis=-1)


def floored_beta(beta: jax.Array, floor: jax.Array) -> jax.Array:
    """The termination probability with a floor b (config `beta_floor`): b + (1 - b) beta  [..., O].

    Every option hands the choice back with probability >= b at every step, so its expected
    duration is <= 1 / b however far the learned beta falls (the collapse of docs/options.md: the
    dominant option's beta -> 0.01, so the policy over options is almost never asked again). This is
    the "epsilon" of DAC's high-level policy (Zhang & Whiteson 2019: the option is re-chosen at every
    step through pi^H(w_t|s_t, w_{t-1}) = (1 - beta) [w_t = w_{t-1}] + beta pi_Omega(w_t|s_t)) held
    above b. b = 0 returns `beta` itself (bit for bit: the switch is off).
    """
    return jnp.where(floor > 0, floor + (1.0 - floor) * beta, beta)


def take(x: jax.Array, option: jax.Array) -> jax.Array:
    """x [B, O] -> x[b, option[b]] [B]."""
    return jnp.take_along_axis(x, option[..., None], axis=-1)[..., 0]


# --- acting -------------------------------------------------------------------------------------
def choose_option(nets: OptionCriticNets, params: dict, obs: jax.Array, q: jax.Array,
                  epsilon: jax.Array, rng: jax.Array, active: jax.Array | None = None) -> jax.Array:
    """w ~ pi_Omega(.|s): epsilon-greedy over q [N, O], or the learned softmax at obs [N, D], each
    reweighted by the interest functions when they are on (`policy_logits`); only the `active`
    options [O] (`nets.active(hp)`; None: all) can be chosen."""
    logits = policy_logits(nets, params, obs, q, epsilon, active)
    if logits is None:
        return sample_epsilon_greedy(rng, q, epsilon, active)
    return sample_softmax(rng, logits, active)


def after_step(nets: OptionCriticNets, params: dict, hp: HParams, option: jax.Array,
               next_obs: jax.Array, reset_obs: jax.Array, done: jax.Array,
               rng: jax.Array, choose: Callable[..., jax.Array] | None = None
               ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Termination and next option on arrival at s_{t+1} (observations as the agent sees them).

    next_obs [N, D] is the true s_{t+1}; reset_obs [N, D] the observation the env continues from
    (== next_obs unless done); `choose` the acting policy's pi_Omega (`agent.Policy.choose`;
    default `choose_option`). Returns (option_terminated [N] bool, next_option [N], next_q [N, O],
    next_beta [N, O]); next_beta is the floored termination probability (`floored_beta`), which the
    draw, the targets and the option statistics all use.
    """
    choose = choose if choose is not None else functools.partial(choose_option, nets)
    k_term, k_opt = jax.random.split(rng)
    next_q = nets.q(params, next_obs)
    next_beta = nets.beta(params, next_obs)
    if nets.termination is not None:  # PPO has no terminations to floor
        next_beta = floored_beta(next_beta, hp.beta_floor)  # b + (1 - b) beta (0: off)
    terminated = jax.random.uniform(k_term, option.shape) < take(next_beta, option)
    choose_obs = jnp.where(done[:, None], reset_obs, next_obs)
    q_choose = jnp.where(done[:, None], nets.q(params, reset_obs), next_q)
    new_option = choose(params, choose_obs, q_choose, hp.epsilon, k_opt, nets.active(hp))
    next_option = jnp.where(done | terminated, new_option, option)
    return terminated, next_option, next_q, next_beta
