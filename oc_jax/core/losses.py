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

Collapse remedies (each off by default; docs/algorithm.md, "Collapse remedies"): DEOC's diversity
reward (`option_diversity`, `diversity_reward`; Kamat & Precup 2020), interest functions over the
policy over options (`selection.policy_logits`; Khetarpal et al. 2020), an entropy floor on a learned
policy over options (`entropy_floor_loss`), a floor on the termination probability
(`selection.floored_beta`), a rate prior on beta toward a target duration (`termination_rate_prior`)
and the termination margin eta annealed to 0 (`train.eta_schedule`).

Padded option axis (config `max_options`): the functions over options take `active`, an [O] bool
mask of the options in play (None: all). Inactive options are excluded from max Q, V_Omega and the
softmax policy over options; their losses have no samples, hence no gradient.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from oc_jax.core.networks import OptionCriticNets, gaussian_entropy, gaussian_log_prob
from oc_jax.core.selection import floored_beta, mask_options, option_value, policy_logits, take


# --- bootstrap value of the targets ----------------------------------------------------------
def bootstrap_value(nets: OptionCriticNets, params: dict, obs: jax.Array, q: jax.Array,
                    active: jax.Array | None = None, epsilon: jax.Array | float = 0.0) -> jax.Array:
    """V*(s) of the Q_U bootstrap: max Q for epsilon-greedy (the paper), E_pi Q for a categorical
    policy over options (softmax, or pi_I with interest functions, whose epsilon-greedy base uses
    `epsilon`). [...]"""
    logits = policy_logits(nets, params, obs, q, epsilon, active)
    if logits is None:
        return jnp.max(mask_options(q, active), axis=-1)
    return option_value(q, jax.nn.softmax(mask_options(logits, active), axis=-1))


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
                clip_eps: jax.Array = 0.0, clip: jax.Array | bool = False) -> jax.Array:
    """(Q_U - Q_Omega(s_t, w_t))^2 with Q_U held fixed (Algorithm 1, line 22). [B]

    With `clip` on (a traced bool switch), PPO's clipped value loss:
    max((Q - G)^2, (Q_old + clip(Q - Q_old, -eps, eps) - G)^2).
    """
    target = jax.lax.stop_gradient(target)
    loss = jnp.square(target - q)
    if q_old is None:
        return loss
    q_clipped = q_old + jnp.clip(q - q_old, -clip_eps, clip_eps)
    return jnp.where(clip, jnp.maximum(loss, jnp.square(target - q_clipped)), loss)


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


def gaussian_kl(mean_p: jax.Array, log_std_p: jax.Array, mean_q: jax.Array,
                log_std_q: jax.Array) -> jax.Array:
    """KL(N(mu_p, sigma_p) || N(mu_q, sigma_q)) of diagonal Gaussians, summed over the last axis:
    sum_a log(sigma_q / sigma_p) + (sigma_p^2 + (mu_p - mu_q)^2) / (2 sigma_q^2) - 1/2."""
    var_p, var_q = jnp.exp(2.0 * log_std_p), jnp.exp(2.0 * log_std_q)
    return jnp.sum(log_std_q - log_std_p + (var_p + jnp.square(mean_p - mean_q)) / (2.0 * var_q) - 0.5,
                   axis=-1)


def option_diversity(mean: jax.Array, log_std: jax.Array, active: jax.Array | None = None) -> jax.Array:
    """D(s): mean over ordered pairs w != w' of active options of KL(pi_w(.|s) || pi_w'(.|s)).

    mean [B, O, A], log_std [O, A] -> [B]; 0 with fewer than two active options. This is the
    diversity of Diversity-Enriched Option-Critic (Kamat & Precup 2020, eq. 6), which rewards
    options whose action distributions differ at s; DEOC's cross-entropy -sum pi_w log pi_w' is
    H(pi_w) + KL(pi_w || pi_w'), and we keep the KL part only (the entropy part is an ordinary
    entropy bonus, `ent_coef`), so identical options score exactly 0 for any action dimension.
    """
    kl = gaussian_kl(mean[:, :, None], log_std[:, None], mean[:, None, :], log_std[None, :])  # [B, O, O]
    width = mean.shape[1]
    on = jnp.ones((width,), bool) if active is None else active
    pair = (on[:, None] & on[None, :]) & ~jnp.eye(width, dtype=bool)  # [O, O]
    n = pair.sum()
    return jnp.where(n > 0, jnp.sum(jnp.where(pair, kl, 0.0), axis=(1, 2)) / jnp.maximum(n, 1), 0.0)


def diversity_reward(reward: jax.Array, diversity: jax.Array, tau: jax.Array) -> jax.Array:
    """DEOC's augmented reward (Kamat & Precup 2020, eq. 7): r~ = (1 - tau) r + tau D(s_t) [B].
    tau = 0 returns `reward` itself (bit for bit: the switch is off)."""
    return jnp.where(tau > 0, (1.0 - tau) * reward + tau * diversity, reward)


def entropy_floor_loss(entropy: jax.Array, floor: jax.Array, coef: jax.Array) -> jax.Array:
    """Hinge below an entropy floor on the policy over options: coef * max(0, h_min - H(pi(.|s')))
    [B] (0 where H >= h_min, and everywhere when h_min = 0). Unlike PPOC's bonus ent_coef * H
    (Klissarov et al. 2017, "Learnings Options End-to-End for Continuous Action Tasks", its
    entropy regulariser on the policy over options), it
    leaves a policy over options above the floor untouched and pushes back only as it nears a
    deterministic choice (the collapse of usage onto one option)."""
    return jnp.where(floor > 0, coef * jnp.maximum(floor - entropy, 0.0), 0.0)


def bernoulli_kl(p: jax.Array, q: jax.Array, eps: float = 1e-6) -> jax.Array:
    """KL(Bernoulli(p) || Bernoulli(q)) = p log(p / q) + (1 - p) log((1 - p) / (1 - q)), elementwise,
    both clipped to [eps, 1 - eps] (finite values and gradients at 0 and 1)."""
    p, q = jnp.clip(p, eps, 1.0 - eps), jnp.clip(q, eps, 1.0 - eps)
    return p * jnp.log(p / q) + (1.0 - p) * jnp.log((1.0 - p) / (1.0 - q))


def termination_rate_prior(beta: jax.Array, option: jax.Array, live: jax.Array, option_width: int,
                           target_duration: jax.Array, coef: jax.Array) -> jax.Array:
    """Rate prior on each option's termination toward a target duration D -> [O] (minimised):

        coef * KL(Bernoulli(mean beta_w) || Bernoulli(1 / D)),

    mean beta_w = the mean of beta_w(s_{t+1}) over w's live (non-terminal) arrivals in the batch
    (beta [B] of each sample's own option, live [B] in {0, 1}). An option whose durations are
    geometric with termination probability beta has mean duration 1 / beta, so the prior pulls each
    option's average termination rate toward 1 / D (duration D) and leaves where it terminates --
    beta's dependence on the state -- to eq. (2). It acts on each option separately, so the dominant
    option's beta cannot fall to ~0.01 (the collapse of docs/options.md) without paying for it; the
    log makes the pull strongest as beta_w -> 0. 0 for an option with no live sample, and everywhere
    when D = 0 (off).
    """
    mean_beta, counts = per_option_mean(beta, option, option_width, weight=live)  # [O]
    kl = bernoulli_kl(mean_beta, 1.0 / jnp.maximum(target_duration, 1.0))
    return jnp.where((target_duration > 0) & (counts > 0), coef * kl, 0.0)


def per_option_mean(values: jax.Array, option: jax.Array, option_width: int,
                    weight: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Mean of `values` [B] over each option's own samples -> (means [O], counts [O]).

    An option with no (weighted) samples gets mean 0 and count 0, so it adds no gradient.
    """
    mask = jax.nn.one_hot(option, option_width, dtype=values.dtype)  # [B, O]
    if weight is not None:
        mask = mask * weight[:, None]
    counts = mask.sum(0)
    means = (mask * values[:, None]).sum(0) / jnp.maximum(counts, 1.0)
    return means, counts


def standardize(x: jax.Array, on: jax.Array | bool) -> jax.Array:
    """(x - mean) / (std + 1e-8) over the minibatch when the traced bool switch `on` is set, else x."""
    z = (x - x.mean()) / (x.std() + 1e-8)
    return jnp.where(on, z, x)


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
    width = nets.option_width
    opt_mean, opt_log_std = nets.pi_w(params, mb.obs, mb.option)  # [B, A] each
    log_prob = gaussian_log_prob(mb.action, opt_mean, opt_log_std)
    advantage = standardize(mb.advantage, hp.normalize_advantage)
    pg = ppo_clip_loss(log_prob, mb.log_prob, advantage, hp.clip_eps)
    entropy = gaussian_entropy(opt_log_std)

    # no termination gradient at terminal states: the episode (and option) ends regardless
    live = 1.0 - mb.terminated.astype(jnp.float32)
    if nets.termination is not None:
        # beta_w(s_{t+1}), floored as in acting (`floored_beta`: b + (1 - b) beta; b = 0: beta)
        beta = take(floored_beta(nets.beta(params, mb.next_obs), hp.beta_floor), mb.option)
        term = termination_loss(beta, mb.termination_advantage)
        # rate prior toward the target duration: KL(Bern(mean beta_w) || Bern(1 / D)) per option
        rate_o = termination_rate_prior(beta, mb.option, live, width, hp.beta_target_duration,
                                        hp.beta_reg_coef)
    else:
        term = jnp.zeros_like(pg)
        rate_o = jnp.zeros((width,), pg.dtype)

    q = take(nets.q(params, mb.obs), mb.option)
    vf = critic_loss(q, mb.target, mb.q_old, hp.clip_eps, hp.clip_value_loss)

    pg_o, counts = per_option_mean(pg, mb.option, width)
    ent_o, _ = per_option_mean(entropy, mb.option, width)
    term_o, term_counts = per_option_mean(term, mb.option, width, weight=live)
    vf_o, _ = per_option_mean(vf, mb.option, width)
    total = jnp.sum(pg_o - hp.ent_coef * ent_o + term_o + hp.vf_coef * vf_o) + jnp.sum(rate_o)
    ratio = jnp.exp(log_prob - mb.log_prob)
    metrics = {
        "loss/policy": pg.mean(), "loss/termination": term.mean(), "loss/critic": vf.mean(),
        "loss/entropy": entropy.mean(),
        "loss/clip_frac": jnp.mean(jnp.abs(ratio - 1.0) > hp.clip_eps),
        "loss/approx_kl": jnp.mean((ratio - 1.0) - jnp.log(ratio)),
        "counts": counts, "term_counts": term_counts,
    }
    if nets.selector is not None or nets.interest is not None:  # a learned policy over options
        active = nets.active(hp)
        logits = policy_logits(nets, params, mb.next_obs, mb.next_q, hp.epsilon, active)
        omega, omega_ent = option_policy_loss(logits, mb.next_q, mb.next_beta * live,
                                              hp.option_ent_coef, active)
        # entropy floor on pi_Omega: the hinge of `entropy_floor_loss` beside PPOC's entropy bonus
        # (Klissarov et al. 2017), on every live sample
        floor = entropy_floor_loss(omega_ent, hp.option_ent_floor, hp.option_ent_floor_coef) * live
        total = total + omega.mean() + floor.mean()
        metrics["loss/option_policy"] = omega.mean()
        metrics["loss/option_entropy"] = omega_ent.mean()
        metrics["loss/option_entropy_floor"] = floor.mean()
    return total, metrics
