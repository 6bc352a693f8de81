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
(`advantage: gae`, lambda = hp.gae_lambda), from the acting-time networks, fixed over the K epochs.
Gradient clipping: each network (and each option) is clipped to max_grad_norm, or, with the traced
switch `global_grad_clip`, the norm of all gradients together is, as PPO implementations do.
`anneal_lr` scales lr linearly to 0 over the run (train.lr_schedule passes the scale).

Padded networks (config `max_options`): inactive options have no samples, so no gradient; their
policy/termination parameters and Adam states are gated like a starved option's, and the critic's
(and selector's) output columns for them get exactly zero gradient, so Adam leaves them unchanged.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax

from oc_jax.core.config import HParams
from oc_jax.core.losses import (
    LossInputs,
    bootstrap_value,
    continuation,
    lambda_returns,
    option_critic_loss,
    option_probs,
    option_value,
    reward_hat,
    take,
    termination_advantage,
)
from oc_jax.core.networks import OptionCriticNets
from oc_jax.core.rollout import Transition

PER_OPTION = ("policy", "termination")  # param groups stacked over options (when present)


def make_optimizer(hp: HParams, lr_scale: jax.Array | float = 1.0) -> optax.GradientTransformation:
    """Adam(lr * lr_scale) after clipping each network's (and option's) gradient norm to
    max_grad_norm (to inf, a no-op, under global_grad_clip); built from traced hyper-parameters
    inside jit (the state depends on neither, so lr and the clip may change per step)."""
    per_network = jnp.where(hp.global_grad_clip > 0.5, jnp.inf, hp.max_grad_norm)
    return optax.chain(optax.clip_by_global_norm(per_network), optax.adam(hp.lr * lr_scale, eps=1e-5))


def init_opt_state(params: dict, hp: HParams) -> dict:
    tx = make_optimizer(hp)
    return {k: jax.vmap(tx.init)(v) if k in PER_OPTION else tx.init(v) for k, v in params.items()}


def _select(mask: jax.Array, new: Any, old: Any) -> Any:
    """Per-option select over a pytree whose leaves have a leading [O] axis."""
    return jax.tree.map(
        lambda n, o: jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o), new, old)


def apply_gradients(params: dict, opt_state: dict, grads: dict, hp: HParams,
                    counts: dict[str, jax.Array],
                    lr_scale: jax.Array | float = 1.0) -> tuple[dict, dict]:
    """One optimizer step; `counts[group]` [O] gates each option's step for per-option groups."""
    norm = optax.tree.norm(grads)
    scale = jnp.where(hp.global_grad_clip > 0.5,
                      jnp.minimum(1.0, hp.max_grad_norm / jnp.maximum(norm, 1e-12)), 1.0)
    grads = jax.tree.map(lambda g: g * scale, grads)
    tx = make_optimizer(hp, lr_scale)
    new_params, new_state = {}, {}
    for k in params:
        if k in PER_OPTION:
            upd, st = jax.vmap(tx.update)(grads[k], opt_state[k], params[k])
            p = optax.apply_updates(params[k], upd)
            has = counts[k] > 0
            new_params[k], new_state[k] = _select(has, p, params[k]), _select(has, st, opt_state[k])
        else:
            upd, new_state[k] = tx.update(grads[k], opt_state[k], params[k])
            new_params[k] = optax.apply_updates(params[k], upd)
    return new_params, new_state


def prepare(nets: OptionCriticNets, params: dict, batch: Transition, hp: HParams,
            advantage: str = "one_step") -> LossInputs:
    """Fix this update's targets with the rollout-time networks, then flatten [T, N] -> [B]."""
    active = nets.active(hp)  # [O] options in play (None: all)
    v_star = bootstrap_value(nets, params, batch.next_obs, batch.next_q, active)  # [T, N]
    cont = continuation(batch.next_q, batch.next_beta, batch.option, v_star)  # U(s', w)
    r_hat = reward_hat(batch.reward, batch.option_terminated, hp.deliberation_cost)
    if advantage == "gae":
        target = lambda_returns(r_hat, batch.terminated, batch.terminated | batch.truncated, cont,
                                hp.gamma, hp.gae_lambda)
    else:  # the paper's one-step Q_U (section 1.1)
        target = r_hat + hp.gamma * (1.0 - batch.terminated.astype(r_hat.dtype)) * cont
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


def sgd_step(nets: OptionCriticNets, params: dict, opt_state: dict, mb: LossInputs, hp: HParams,
             lr_scale: jax.Array | float = 1.0) -> tuple[dict, dict, dict]:
    """One minibatch: gradients of the summed option-critic loss, then the per-option step."""
    grads, metrics = jax.grad(option_critic_loss, has_aux=True)(params, nets, mb, hp)
    counts = {"policy": metrics.pop("counts"), "termination": metrics.pop("term_counts")}
    params, opt_state = apply_gradients(params, opt_state, grads, hp, counts, lr_scale)
    return params, opt_state, metrics


def update(nets: OptionCriticNets, params: dict, opt_state: dict, batch: Transition, hp: HParams,
           rng: jax.Array, epochs: int, num_minibatches: int, advantage: str = "one_step",
           lr_scale: jax.Array | float = 1.0) -> tuple[dict, dict, dict]:
    """K epochs x M shuffled minibatches over one horizon of transitions -> (params, opt, metrics)."""
    data = prepare(nets, params, batch, hp, advantage)
    n = data.obs.shape[0]

    def epoch(carry, key):
        perm = jax.random.permutation(key, n)
        mbs = jax.tree.map(lambda x: x[perm].reshape((num_minibatches, -1) + x.shape[1:]), data)
        mbs = shard_minibatches(mbs)  # split over the mesh's env axis, if any (sharding.py)

        def minibatch(carry, mb):
            p, s = carry
            p, s, m = sgd_step(nets, p, s, mb, hp, lr_scale)
            return (p, s), m

        carry, m = jax.lax.scan(minibatch, carry, mbs)
        return carry, m

    (params, opt_state), metrics = jax.lax.scan(epoch, (params, opt_state),
                                                jax.random.split(rng, epochs))
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["adv/mean"], metrics["adv/std"] = data.advantage.mean(), data.advantage.std()
    metrics["q_u/mean"] = data.target.mean()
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
