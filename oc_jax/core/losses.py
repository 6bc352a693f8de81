"""The paper's math: the Q_U / lambda-return targets and the losses (pi_Omega itself: selection.py).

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

Beyond the paper (each a config switch, README "Algorithm switches"): lambda-returns with option-aware
bootstrapping (`advantage: gae`, PPOC), a learned softmax policy over options (`option_policy:
softmax`, PPOC), PPO's clipped value loss and per-minibatch advantage standardisation. With one option
and no terminations the same functions are exactly PPO with GAE (`algo: ppo`).

Padded option axis (config `max_options`): the functions over options take `active`, an [O] bool
mask of the options in play (None: all). Inactive options are excluded from max Q, V_Omega and the
softmax policy over options; their losses have no samples, hence no gradient.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from oc_jax.core.networks import OptionCriticNets, gaussian_entropy, gaussian_log_prob
from oc_jax.core.selection import mask_options, option_value, take


# --- bootstrap value of the targets ----------------------------------------------------------
def bootstrap_value(nets: OptionCriticNets, params: dict, obs: jax.Array, q: jax.Array,
                    active: jax.Array | None = None) -> jax.Array:
    """V*(s) of the Q_U bootstrap: max Q for epsilon-greedy (the paper), E_pi Q for softmax. [...]"""
    if nets.selector is None:
        return jnp.max(mask_options(q, active), axis=-1)
    return option_value(q, jax.nn.softmax(mask_options(nets.option_logits(params, obs), active),
                                          axis=-1))


# --- targets -------------------------------------------------------------------------------------
def continuation(next_q: jax.Array, next_beta: jax.Array, option: jax.Array,
                 next_v: jax.Array) -> jax.Array:
    """U(s_{t+1}, w_t) = (1 - beta_w(s')) Q(s', w_t) + beta_w(s') V*(s')  [B] (section 1.1).

    V* is max_w' Q(s', w') for the paper's epsilon-greedy policy over options, and the expected
    value sum_w' pi_Omega(w'|s') Q(s', w') under a learned softmax policy over options.
    """
    beta = take(next_beta, option)
    return (1.0 - beta) * take(next_q, option) + beta * next_v


def reward_hat(reward: jax.Array, option_terminated: jax.Array,
               deliberation_cost: jax.Array) -> jax.Array:
    """r_hat = r_t - c * [w_t terminated at s_{t+1}]  (Algorithm 1, line 8)."""
    return reward - deliberation_cost * option_terminated.astype(reward.dtype)


def q_u_target(reward: jax.Array, terminated: jax.Array, option_terminated: jax.Array,
               next_q: jax.Array, next_beta: jax.Array, option: jax.Array, gamma: jax.Array,
               deliberation_cost: jax.Array, next_v: jax.Array | None = None) -> jax.Array:
    """One-step Q_U(s_t, w_t, a_t) (section 1.1), all [B] except next_q/next_beta [B, O]:

        Q_U = r_hat + gamma * (1 - terminal_{t+1}) * U(s_{t+1}, w_t)

    with V* = max Q(s', .) unless `next_v` is given. `terminated` masks the whole bootstrap (both
    terms, discounted); a truncated step bootstraps.
    """
    next_v = jnp.max(next_q, axis=-1) if next_v is None else next_v
    cont = continuation(next_q, next_beta, option, next_v)
    r_hat = reward_hat(reward, option_terminated, deliberation_cost)
    return r_hat + gamma * (1.0 - terminated.astype(reward.dtype)) * cont


def lambda_returns(r_hat: jax.Array, terminated: jax.Array, done: jax.Array, cont: jax.Array,
                   gamma: jax.Array, lam: jax.Array) -> jax.Array:
    """Option-aware lambda-returns G_t over a rollout, all [T, N] (PPOC's GAE with Q as baseline):

        G_t = r_hat_t + gamma (1 - terminal_{t+1}) [(1 - lam) U_t + lam G_{t+1}]

    where U_t = U(s_{t+1}, w_t) (`continuation`) and G_{t+1}, the return of the *next* sample
    (s_{t+1}, w_{t+1}), is replaced by U_t where the episode ended at s_{t+1} (truncation: bootstrap
    from the true s_{t+1}) and after the last step of the rollout. On-policy, w_{t+1} continues w_t
    with prob. 1 - beta and is drawn from pi_Omega otherwise, so G_{t+1} is an estimate of U_t.
    lam = 0 gives the one-step Q_U exactly; with one option that never terminates, G_t - V(s_t) is
    GAE(lambda) (Schulman et al., 2016).
    """
    not_term = 1.0 - terminated.astype(r_hat.dtype)
    chain = 1.0 - done.astype(r_hat.dtype)

    def back(g_next, x):
        r, nt, ch, u = x
        g_follow = ch * g_next + (1.0 - ch) * u
        g = r + gamma * nt * ((1.0 - lam) * u + lam * g_follow)
        return g, g

    _, g = jax.lax.scan(back, cont[-1], (r_hat, not_term, chain, cont), reverse=True)
    return g


def termination_advantage(next_q: jax.Array, option: jax.Array, next_v: jax.Array,
                          eta: jax.Array) -> jax.Array:
    """Q_Omega(s_{t+1}, w_t) - V_Omega(s_{t+1}) + eta  (eq. 2), [B]; V_Omega under the active
    policy over options (`option_value`)."""
    return take(next_q, option) - next_v + eta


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


def critic_loss(q: jax.Array, target: jax.Array, q_old: jax.Array | None = None,
                clip_eps: jax.Array = 0.0, clip: jax.Array = 0.0) -> jax.Array:
    """(Q_U - Q_Omega(s_t, w_t))^2 with Q_U held fixed (Algorithm 1, line 22). [B]

    With `clip` on (a traced 0/1 switch), PPO's clipped value loss:
    max((Q - G)^2, (Q_old + clip(Q - Q_old, -eps, eps) - G)^2).
    """
    target = jax.lax.stop_gradient(target)
    loss = jnp.square(target - q)
    if q_old is None:
        return loss
    q_clipped = q_old + jnp.clip(q - q_old, -clip_eps, clip_eps)
    return jnp.where(clip > 0.5, jnp.maximum(loss, jnp.square(target - q_clipped)), loss)


def option_policy_loss(logits: jax.Array, q: jax.Array, weight: jax.Array, ent_coef: jax.Array,
                       active: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Learned softmax policy over options at the arrival states s_{t+1} -> (loss [B], entropy [B]).

    The option-value on arrival, U(s', w) = (1 - beta_w(s')) Q(s', w) + beta_w(s') V_Omega(s'),
    depends on pi_Omega only through V_Omega(s') = sum_w' pi_Omega(w'|s') Q(s', w'), so
    dU/dtheta = beta_w(s') sum_w' dpi_Omega(w'|s')/dtheta Q(s', w'): an exact expectation over
    options (no sampled option, so no baseline is needed and none depends on the chosen option).
    loss = -weight * (sum_w' pi Q + ent_coef H(pi)) with weight = stop_grad(beta_w(s')) [B],
    logits / q [B, O]; inactive options (`active`) have probability 0 and add nothing.
    """
    log_p = jax.nn.log_softmax(mask_options(logits, active), axis=-1)
    p = jnp.exp(log_p)
    entropy = -jnp.sum(p * mask_options(log_p, active, 0.0), axis=-1)
    value = jnp.sum(p * jax.lax.stop_gradient(q), axis=-1)
    return -jax.lax.stop_gradient(weight) * (value + ent_coef * entropy), entropy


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


def standardize(x: jax.Array, on: jax.Array) -> jax.Array:
    """(x - mean) / (std + 1e-8) over the minibatch when the traced switch `on` is 1, else x."""
    z = (x - x.mean()) / (x.std() + 1e-8)
    return jnp.where(on > 0.5, z, x)


# --- the option-critic objective on one minibatch -------------------------------------------------
class LossInputs(NamedTuple):
    """A flat minibatch ([B] unless noted) with the fixed targets of this update."""

    obs: jax.Array  # [B, D]
    next_obs: jax.Array  # [B, D] true s_{t+1}
    option: jax.Array  # int32
    action: jax.Array  # [B, A] unclipped sample
    log_prob: jax.Array  # log pi_old(a|s, w)
    terminated: jax.Array  # bool
    advantage: jax.Array  # Q_U (or lambda-return) - Q_old(s_t, w_t)
    target: jax.Array  # Q_U (or lambda-return G_t)
    q_old: jax.Array  # Q_old(s_t, w_t)
    termination_advantage: jax.Array  # Q_old(s', w) - V_old(s') + eta
    next_q: jax.Array  # [B, O] Q_old(s_{t+1}, .)
    next_beta: jax.Array  # beta_old_w(s_{t+1}) of the sample's option


def option_critic_loss(params: dict, nets: OptionCriticNets, mb: LossInputs,
                       hp) -> tuple[jax.Array, dict]:
    """Sum over options of each option's mean PPO, termination and critic loss on its samples
    (+ the softmax policy-over-options loss when there is one)."""
    num_options = nets.num_options
    mean, log_std = nets.pi(params, mb.obs)  # [B, O, A], [O, A]
    opt_mean = jnp.take_along_axis(mean, mb.option[:, None, None], axis=1)[:, 0]  # [B, A]
    opt_log_std = log_std[mb.option]  # [B, A]
    log_prob = gaussian_log_prob(mb.action, opt_mean, opt_log_std)
    advantage = standardize(mb.advantage, hp.normalize_advantage)
    pg = ppo_clip_loss(log_prob, mb.log_prob, advantage, hp.clip_eps)
    entropy = gaussian_entropy(opt_log_std)

    # no termination gradient at terminal states: the episode (and option) ends regardless
    live = 1.0 - mb.terminated.astype(jnp.float32)
    if nets.termination is not None:
        beta = take(nets.beta(params, mb.next_obs), mb.option)  # beta_w(s_{t+1})
        term = termination_loss(beta, mb.termination_advantage)
    else:
        term = jnp.zeros_like(pg)

    q = take(nets.q(params, mb.obs), mb.option)
    vf = critic_loss(q, mb.target, mb.q_old, hp.clip_eps, hp.clip_value_loss)

    pg_o, counts = per_option_mean(pg, mb.option, num_options)
    ent_o, _ = per_option_mean(entropy, mb.option, num_options)
    term_o, term_counts = per_option_mean(term, mb.option, num_options, weight=live)
    vf_o, _ = per_option_mean(vf, mb.option, num_options)
    total = jnp.sum(pg_o - hp.ent_coef * ent_o + term_o + hp.vf_coef * vf_o)
    ratio = jnp.exp(log_prob - mb.log_prob)
    metrics = {
        "loss/policy": pg.mean(), "loss/termination": term.mean(), "loss/critic": vf.mean(),
        "loss/entropy": entropy.mean(),
        "loss/clip_frac": jnp.mean(jnp.abs(ratio - 1.0) > hp.clip_eps),
        "loss/approx_kl": jnp.mean((ratio - 1.0) - jnp.log(ratio)),
        "counts": counts, "term_counts": term_counts,
    }
    if nets.selector is not None:
        omega, omega_ent = option_policy_loss(nets.option_logits(params, mb.next_obs), mb.next_q,
                                              mb.next_beta * live, hp.option_ent_coef,
                                              nets.active(hp))
        total = total + omega.mean()
        metrics["loss/option_policy"] = omega.mean()
        metrics["loss/option_entropy"] = omega_ent.mean()
    return total, metrics
