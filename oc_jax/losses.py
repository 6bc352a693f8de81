"""The paper's math: policy over options, V_Omega, the Q_U target, and the three losses.

All functions are pure and work on flat batches ([B] samples, [O] options). Index conventions, as
in the paper (section 1.1) and Option-Critic:

* a sample t carries (s_t, w_t, a_t, r_t, s_{t+1}); s_{t+1} is the *true* next state (before any
  auto-reset), so a time-limit truncation bootstraps from it and a termination does not;
* beta is always evaluated at s_{t+1} for the option w_t that was active on arrival there
  (both in the Q_U target and in the termination loss) -- never at s_t;
* Q_U and the advantages are computed once per update from the rollout-time networks (Algorithm 1,
  line 16) and held fixed over the K epochs, like PPO's returns.

Each loss is returned per sample; `per_option_mean` averages them over each option's *own* samples
(an option with no samples contributes 0), and `option_critic_loss` sums the options' means.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from oc_jax.networks import OptionCriticNets, gaussian_entropy, gaussian_log_prob


# --- policy over options ---------------------------------------------------------------------------
def epsilon_greedy_probs(q: jax.Array, epsilon: jax.Array) -> jax.Array:
    """pi_Omega(w|s) for epsilon-greedy over Q_Omega: q [..., O] -> probs [..., O].

    With probability epsilon a uniformly random option (the greedy one included), else the greedy
    one (ties broken to the lowest index, as argmax does).
    """
    num_options = q.shape[-1]
    greedy = jax.nn.one_hot(jnp.argmax(q, axis=-1), num_options)
    return (1.0 - epsilon) * greedy + epsilon / num_options


def option_value(q: jax.Array, epsilon: jax.Array) -> jax.Array:
    """V_Omega(s) = sum_w pi_Omega(w|s) Q_Omega(s, w) under epsilon-greedy: [..., O] -> [...]."""
    return jnp.sum(epsilon_greedy_probs(q, epsilon) * q, axis=-1)


def select_option(rng: jax.Array, q: jax.Array, epsilon: jax.Array) -> jax.Array:
    """Sample w ~ epsilon-greedy(Q_Omega(s, .)): q [..., O] -> int32 [...]."""
    k_explore, k_random = jax.random.split(rng)
    random = jax.random.randint(k_random, q.shape[:-1], 0, q.shape[-1])
    explore = jax.random.uniform(k_explore, q.shape[:-1]) < epsilon
    return jnp.where(explore, random, jnp.argmax(q, axis=-1)).astype(jnp.int32)


def take(x: jax.Array, option: jax.Array) -> jax.Array:
    """x [B, O] -> x[b, option[b]] [B]."""
    return jnp.take_along_axis(x, option[..., None], axis=-1)[..., 0]


# --- targets -------------------------------------------------------------------------------------
def q_u_target(reward: jax.Array, terminated: jax.Array, option_terminated: jax.Array,
               next_q: jax.Array, next_beta: jax.Array, option: jax.Array, gamma: jax.Array,
               deliberation_cost: jax.Array) -> jax.Array:
    """One-step Q_U(s_t, w_t, a_t) (section 1.1), all [B] except next_q/next_beta [B, O]:

        r_hat = r_t - c * [w_t terminated at s_{t+1}]                     (Algorithm 1, line 8)
        Q_U   = r_hat + gamma * (1 - terminal_{t+1}) *
                ((1 - beta_w(s_{t+1})) Q(s_{t+1}, w_t) + beta_w(s_{t+1}) max_w' Q(s_{t+1}, w'))

    `terminated` masks the whole bootstrap (both terms, discounted); a truncated step bootstraps.
    """
    beta = take(next_beta, option)
    continuation = (1.0 - beta) * take(next_q, option) + beta * jnp.max(next_q, axis=-1)
    r_hat = reward - deliberation_cost * option_terminated.astype(reward.dtype)
    return r_hat + gamma * (1.0 - terminated.astype(reward.dtype)) * continuation


def termination_advantage(next_q: jax.Array, option: jax.Array, epsilon: jax.Array,
                          eta: jax.Array) -> jax.Array:
    """Q_Omega(s_{t+1}, w_t) - V_Omega(s_{t+1}) + eta  (eq. 2), [B]."""
    return take(next_q, option) - option_value(next_q, epsilon) + eta


# --- losses (per sample; minimised) --------------------------------------------------------------
def ppo_clip_loss(log_prob: jax.Array, old_log_prob: jax.Array, advantage: jax.Array,
                  clip_eps: jax.Array) -> jax.Array:
    """-min(rho A, clip(rho, 1-eps, 1+eps) A) with rho = pi/pi_old  (eq. 3), [B]."""
    ratio = jnp.exp(log_prob - old_log_prob)
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return -jnp.minimum(ratio * advantage, clipped * advantage)


def termination_loss(beta: jax.Array, advantage: jax.Array) -> jax.Array:
    """beta_w(s_{t+1}) * stop_grad(Q - V + eta): its gradient is dbeta/dphi (Q - V + eta), so a
    descent step lowers beta where the option is better than average (+eta) and raises it where
    it is worse (eq. 2, Algorithm 1 line 21). [B]"""
    return beta * jax.lax.stop_gradient(advantage)


def critic_loss(q: jax.Array, target: jax.Array) -> jax.Array:
    """(Q_U - Q_Omega(s_t, w_t))^2 with Q_U held fixed (Algorithm 1, line 22). [B]"""
    return jnp.square(jax.lax.stop_gradient(target) - q)


def per_option_mean(values: jax.Array, option: jax.Array, num_options: int,
                    weight: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Mean of `values` [B] over each option's own samples -> (means [O], counts [O]).

    An option with no (weighted) samples gets mean 0 and count 0, so it adds no gradient.
    """
    mask = jax.nn.one_hot(option, num_options, dtype=values.dtype)  # [B, O]
    if weight is not None:
        mask = mask * weight[:, None]
    counts = mask.sum(0)
    means = (mask * values[:, None]).sum(0) / jnp.maximum(counts, 1.0)
    return means, counts


# --- the option-critic objective on one minibatch -------------------------------------------------
class LossInputs(NamedTuple):
    """A flat minibatch ([B] unless noted) with the fixed targets of this update."""

    obs: jax.Array  # [B, D]
    next_obs: jax.Array  # [B, D] true s_{t+1}
    option: jax.Array  # int32
    action: jax.Array  # [B, A] unclipped sample
    log_prob: jax.Array  # log pi_old(a|s, w)
    terminated: jax.Array  # bool
    advantage: jax.Array  # Q_U - Q_old(s_t, w_t)
    target: jax.Array  # Q_U
    termination_advantage: jax.Array  # Q_old(s', w) - V_old(s') + eta


def option_critic_loss(params: dict, nets: OptionCriticNets, mb: LossInputs,
                       hp) -> tuple[jax.Array, dict]:
    """Sum over options of each option's mean PPO, termination and critic loss on its samples."""
    num_options = nets.critic.num_options
    mean, log_std = nets.pi(params, mb.obs)  # [B, O, A], [O, A]
    opt_mean = jnp.take_along_axis(mean, mb.option[:, None, None], axis=1)[:, 0]  # [B, A]
    opt_log_std = log_std[mb.option]  # [B, A]
    log_prob = gaussian_log_prob(mb.action, opt_mean, opt_log_std)
    pg = ppo_clip_loss(log_prob, mb.log_prob, mb.advantage, hp.clip_eps)
    entropy = gaussian_entropy(opt_log_std)

    beta = take(nets.beta(params, mb.next_obs), mb.option)  # beta_w(s_{t+1})
    term = termination_loss(beta, mb.termination_advantage)
    # no termination gradient at terminal states: the episode (and option) ends regardless
    live = 1.0 - mb.terminated.astype(jnp.float32)

    q = take(nets.q(params, mb.obs), mb.option)
    vf = critic_loss(q, mb.target)

    pg_o, counts = per_option_mean(pg, mb.option, num_options)
    ent_o, _ = per_option_mean(entropy, mb.option, num_options)
    term_o, term_counts = per_option_mean(term, mb.option, num_options, weight=live)
    vf_o, _ = per_option_mean(vf, mb.option, num_options)
    total = jnp.sum(pg_o - hp.ent_coef * ent_o + term_o + vf_o)
    ratio = jnp.exp(log_prob - mb.log_prob)
    metrics = {
        "loss/policy": pg.mean(), "loss/termination": term.mean(), "loss/critic": vf.mean(),
        "loss/entropy": entropy.mean(),
        "loss/clip_frac": jnp.mean(jnp.abs(ratio - 1.0) > hp.clip_eps),
        "loss/approx_kl": jnp.mean((ratio - 1.0) - jnp.log(ratio)),
        "counts": counts, "term_counts": term_counts,
    }
    return total, metrics
