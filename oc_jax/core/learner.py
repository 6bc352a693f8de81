"""The update (Algorithm 1, lines 16-22): fixed targets, then K epochs x M minibatches of Adam steps.

Per-option optimizers. Algorithm 1 loops over options, updating pi_w and beta_w on w's own samples.
Here all options are updated in one compiled pass: the policy and termination parameters are stacked
over the option axis (networks.py), so `jax.vmap(tx.update)` gives each option its *own* Adam state
(moments and step count) and its own gradient-norm clip, and an option with no samples in a
minibatch keeps its parameters and optimizer state unchanged (no Adam-momentum drift while starved).
The shared critic Q_Omega (and the softmax policy over options, when learned) takes one step on the
sum of the options' losses. The result equals a per-option loop for pi and beta exactly
(tests/test_learner.py).

Targets (`prepare`): the paper's one-step Q_U (`advantage: one_step`) or option-aware lambda-returns
(`advantage: gae`, lambda = hp.gae_lambda), from the acting-time networks, fixed over the K epochs;
with `diversity_coef` > 0 their reward is DEOC's r~ = (1 - tau) r + tau D(s_t) (losses.py).
Gradient clipping: each network (and each option) is clipped to max_grad_norm, or, with the traced
switch `global_grad_clip`, the norm of all gradients together is, as PPO implementations do.
`anneal_lr` scales lr linearly to 0 over the run (train.lr_schedule passes the scale).

Flat groups (`FlatGroups`): inside `update` each network's parameters and Adam moments are one flat
array ([P], or [O, P] per option) for the whole K x M scan, so a minibatch step runs a few large
optimizer kernels rather than a few per leaf, and the loss metrics are summed in the scan's carry
(experiments/results/profile/README.md: before/after).

Padded networks (config `max_options`): inactive options have no samples, so no gradient; their
policy/termination parameters and Adam states are gated like a starved option's, and the critic's
(and selector's) output columns for them get exactly zero gradient, so Adam leaves them unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from oc_jax.core.config import HParams
from oc_jax.core.losses import (
    LossInputs,
    bootstrap_value,
    continuation,
    diversity_reward,
    lambda_returns,
    option_critic_loss,
    option_diversity,
    per_option_mean,
    q_u_target,
    reward_hat,
    termination_advantage,
)
from oc_jax.core.networks import OptionCriticNets
from oc_jax.core.rollout import Transition
from oc_jax.core.selection import option_probs, option_value, take

PER_OPTION = ("policy", "termination")  # param groups stacked over options (when present)


def make_optimizer(hp: HParams, lr_scale: jax.Array | float = 1.0) -> optax.GradientTransformation:
    """Adam(lr * lr_scale) after clipping each network's (and option's) gradient norm to
    max_grad_norm (to inf, a no-op, under global_grad_clip); built from traced hyper-parameters
    inside jit (the state depends on neither, so lr and the clip may change per step)."""
    per_network = jnp.where(hp.global_grad_clip, jnp.inf, hp.max_grad_norm)
    return optax.chain(optax.clip_by_global_norm(per_network), optax.adam(hp.lr * lr_scale, eps=1e-5))


def init_opt_state(params: dict, hp: HParams) -> dict:
    tx = make_optimizer(hp)
    return {k: jax.vmap(tx.init)(v) if k in PER_OPTION else tx.init(v) for k, v in params.items()}


def _select(mask: jax.Array, new: Any, old: Any) -> Any:
    """Per-option select over a pytree whose leaves have a leading [O] axis."""
    return jax.tree.map(
        lambda n, o: jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o), new, old)


# --- flat parameter groups -----------------------------------------------------------------------
# Adam and the norm clips are elementwise or whole-group reductions, so they give the same step on
# one flat vector per network ([P], or [O, P] for per-option groups) as on its ~7 leaves. The update
# keeps parameters and Adam moments flat through its K x M minibatch scan (raveled once per update,
# unraveled once at its end), so each minibatch step runs a few large optimizer kernels instead of a
# few per leaf. The rounding is not bit-for-bit that of the per-leaf step (XLA vectorises
# differently shaped loops differently); tests/test_learner.py holds the flat update to the per-option
# loop and to the per-leaf optimizer.
class FlatGroups(NamedTuple):
    """Ravel/unravel each parameter group (and pytrees shaped like it) to/from one flat array."""

    ravel: dict[str, Callable[[Any], jax.Array]]
    unravel: dict[str, Callable[[jax.Array], Any]]

    @classmethod
    def of(cls, params: dict) -> FlatGroups:
        ravel, unravel = {}, {}
        for k, v in params.items():
            if k in PER_OPTION:  # [O, ...] leaves -> [O, P]
                _, un = ravel_pytree(jax.tree.map(lambda x: x[0], v))
                ravel[k], unravel[k] = jax.vmap(lambda t: ravel_pytree(t)[0]), jax.vmap(un)
            else:
                _, un = ravel_pytree(v)
                ravel[k], unravel[k] = (lambda t: ravel_pytree(t)[0]), un
        return cls(ravel, unravel)

    def flat(self, tree: dict) -> dict:
        return {k: self.ravel[k](v) for k, v in tree.items()}

    def tree(self, flat: dict) -> dict:
        return {k: self.unravel[k](v) for k, v in flat.items()}

    def flat_state(self, opt_state: dict) -> dict:
        return {k: _map_moments(v, self.ravel[k]) for k, v in opt_state.items()}

    def tree_state(self, opt_state: dict) -> dict:
        return {k: _map_moments(v, self.unravel[k]) for k, v in opt_state.items()}


def _map_moments(state: Any, f: Callable) -> Any:
    """f applied to the Adam moments (mu, nu) inside one group's optimizer state."""
    is_adam = lambda s: isinstance(s, optax.ScaleByAdamState)  # noqa: E731
    return jax.tree.map(lambda s: s._replace(mu=f(s.mu), nu=f(s.nu)) if is_adam(s) else s, state,
                        is_leaf=is_adam)


def apply_flat_gradients(params: dict, opt_state: dict, grads: dict, hp: HParams,
                         counts: dict[str, jax.Array],
                         lr_scale: jax.Array | float = 1.0) -> tuple[dict, dict]:
    """One optimizer step on flat groups (`FlatGroups`): params/grads {group: [P] or [O, P]}.

    Under `global_grad_clip` all gradients are first scaled by min(1, max_grad_norm / ||g||) over
    every group together; else each network (and each option) is clipped to max_grad_norm by
    `make_optimizer`. `counts[group]` [O] gates each option's step for per-option groups.
    """
    norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in grads.values()))
    scale = jnp.where(hp.global_grad_clip,
                      jnp.minimum(1.0, hp.max_grad_norm / jnp.maximum(norm, 1e-12)), 1.0)
    tx = make_optimizer(hp, lr_scale)
    new_params, new_state = {}, {}
    for k, p in params.items():
        g = grads[k] * scale
        if k in PER_OPTION:
            upd, st = jax.vmap(tx.update)(g, opt_state[k], p)
            has = counts[k] > 0
            new_params[k] = _select(has, optax.apply_updates(p, upd), p)
            new_state[k] = _select(has, st, opt_state[k])
        else:
            upd, new_state[k] = tx.update(g, opt_state[k], p)
            new_params[k] = optax.apply_updates(p, upd)
    return new_params, new_state


def prepare(nets: OptionCriticNets, params: dict, batch: Transition, hp: HParams,
            advantage: str = "one_step") -> LossInputs:
    """Fix this update's targets with the rollout-time networks, then flatten [T, N] -> [B]."""
    active = nets.active(hp)  # [O] options in play (None: all)
    v_star = bootstrap_value(nets, params, batch.next_obs, batch.next_q, active, hp.epsilon)  # [T, N]
    # DEOC (diversity_coef > 0; Kamat & Precup 2020, eq. 7): r~ = (1 - tau) r + tau D(s_t), D from
    # the acting-time policies
    mean, log_std = nets.pi(params, batch.obs)  # [T, N, O, A], [O, A]
    diversity = option_diversity(mean.reshape((-1,) + mean.shape[2:]), log_std, active
                                 ).reshape(batch.reward.shape)
    reward = diversity_reward(batch.reward, diversity, hp.diversity_coef)
    if advantage == "gae":
        cont = continuation(batch.next_q, batch.next_beta, batch.option, v_star)  # U(s', w)
        r_hat = reward_hat(reward, batch.option_terminated, hp.deliberation_cost)
        target = lambda_returns(r_hat, batch.terminated, batch.terminated | batch.truncated, cont,
                                hp.gamma, hp.gae_lambda)
    else:  # the paper's one-step Q_U (section 1.1)
        target = q_u_target(reward, batch.terminated, batch.option_terminated, batch.next_q,
                            batch.next_beta, batch.option, hp.gamma, hp.deliberation_cost, v_star)
    v_next = option_value(batch.next_q,
                          option_probs(nets, params, batch.next_obs, batch.next_q, hp.epsilon, active))
    q_old = take(nets.q(params, batch.obs), batch.option)
    data = LossInputs(
        obs=batch.obs, next_obs=batch.next_obs, option=batch.option, action=batch.action,
        log_prob=batch.log_prob, terminated=batch.terminated, advantage=target - q_old,
        target=target, q_old=q_old,
        termination_advantage=termination_advantage(batch.next_q, batch.option, v_next, hp.eta),
        next_q=batch.next_q, next_beta=take(batch.next_beta, batch.option))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), data)


def flat_sgd_step(nets: OptionCriticNets, fg: FlatGroups, params: dict, opt_state: dict,
                  mb: LossInputs, hp: HParams,
                  lr_scale: jax.Array | float = 1.0) -> tuple[dict, dict, dict]:
    """One minibatch on flat groups: gradients of the summed option-critic loss, then the
    per-option step (`apply_flat_gradients`)."""
    grads, metrics = jax.grad(option_critic_loss, has_aux=True)(fg.tree(params), nets, mb, hp)
    counts = {"policy": metrics.pop("counts"), "termination": metrics.pop("term_counts")}
    params, opt_state = apply_flat_gradients(params, opt_state, fg.flat(grads), hp, counts, lr_scale)
    return params, opt_state, metrics


def advantage_diagnostics(data: LossInputs, option_width: int) -> dict[str, jax.Array]:
    """Per-option scale of this update's fixed advantages and termination advantages ([O] each;
    NaN for an option with no samples): mean A, mean |A| and std A over each option's own samples,
    and mean (Q(s', w) - V(s') + eta) over its non-terminal arrivals (> 0 pushes beta_w down,
    eq. 2), plus each option's share of the samples. data: the flat [B] `prepare` output."""
    a = data.advantage
    mean, n = per_option_mean(a, data.option, option_width)
    mean_abs, _ = per_option_mean(jnp.abs(a), data.option, option_width)
    mean_sq, _ = per_option_mean(jnp.square(a), data.option, option_width)
    live = 1.0 - data.terminated.astype(a.dtype)
    term, n_live = per_option_mean(data.termination_advantage, data.option, option_width, weight=live)
    nan = lambda x, c: jnp.where(c > 0, x, jnp.nan)  # noqa: E731
    return {"diag/adv_mean_by_option": nan(mean, n), "diag/adv_abs_by_option": nan(mean_abs, n),
            "diag/adv_std_by_option": nan(jnp.sqrt(jnp.maximum(mean_sq - mean**2, 0.0)), n),
            "diag/term_adv_by_option": nan(term, n_live),
            "diag/sample_share_by_option": n / jnp.maximum(n.sum(), 1.0)}


def update(nets: OptionCriticNets, params: dict, opt_state: dict, batch: Transition, hp: HParams,
           rng: jax.Array, epochs: int, num_minibatches: int, advantage: str = "one_step",
           lr_scale: jax.Array | float = 1.0,
           diagnostics: bool = False) -> tuple[dict, dict, dict]:
    """K epochs x M shuffled minibatches over one horizon of transitions -> (params, opt, metrics).
    `diagnostics` (static) adds `advantage_diagnostics` of the fixed targets."""
    data = prepare(nets, params, batch, hp, advantage)
    n = data.obs.shape[0]
    fg = FlatGroups.of(params)  # parameters and Adam moments stay flat through the K x M steps

    def epoch(carry, key):
        perm = jax.random.permutation(key, n)
        mbs = jax.tree.map(lambda x: x[perm].reshape((num_minibatches, -1) + x.shape[1:]), data)
        mbs = shard_minibatches(mbs)  # split over the mesh's env axis, if any (sharding.py)

        def minibatch(carry, mb):
            p, s, total = carry
            p, s, m = flat_sgd_step(nets, fg, p, s, mb, hp, lr_scale)
            return (p, s, jax.tree.map(jnp.add, total, m)), None

        carry, _ = jax.lax.scan(minibatch, carry, mbs)
        return carry, None

    carry = (fg.flat(params), fg.flat_state(opt_state))
    mb0 = jax.tree.map(lambda x: x[: n // num_minibatches], data)
    zeros = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype),
                         jax.eval_shape(lambda: flat_sgd_step(nets, fg, *carry, mb0, hp, lr_scale)[2]))
    (params, opt_state, total), _ = jax.lax.scan(epoch, (*carry, zeros), jax.random.split(rng, epochs))
    params, opt_state = fg.tree(params), fg.tree_state(opt_state)
    metrics = jax.tree.map(lambda t: t / (epochs * num_minibatches), total)  # means over K x M steps
    metrics["adv/mean"], metrics["adv/std"] = data.advantage.mean(), data.advantage.std()
    metrics["q_u/mean"] = data.target.mean()
    if diagnostics:
        metrics.update(advantage_diagnostics(data, nets.option_width))
    return params, opt_state, metrics


SEED_AXIS, ENV_AXIS = "seed", "env"  # the device mesh's axes (oc_jax/run/sharding.py)


def shard_minibatches(tree: Any) -> Any:
    """Minibatch leaves [M, B/M, ...] split over the active mesh's env axis (oc_jax/run/sharding.py).

    Identity unless traced under `jax.set_mesh(mesh)` with an env axis of size > 1 (as
    `ShardedTrainer` does), so the unsharded program is unchanged.
    """
    mesh = jax.sharding.get_abstract_mesh()
    if mesh.empty or ENV_AXIS not in mesh.axis_names or mesh.shape[ENV_AXIS] == 1:
        return tree
    spec = jax.sharding.PartitionSpec(None, ENV_AXIS)
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, spec), tree)
