"""The update (Algorithm 1, lines 16-22): fixed targets, then K epochs x M minibatches of Adam steps.

Per-option optimizers. Algorithm 1 loops over options, updating pi_w and beta_w on w's own samples.
Here all options are updated in one compiled pass: the policy and termination parameters are stacked
over the option axis (networks.py), so `jax.vmap(tx.update)` gives each option its *own* Adam state
(moments and step count) and its own gradient-norm clip, and an option with no samples in a
minibatch keeps its parameters and optimizer state unchanged (no Adam-momentum drift while starved).
The shared critic Q_Omega takes one step on the sum of the options' critic losses. The result equals
a per-option loop for pi and beta exactly (tests/test_learner.py).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax

from oc_jax.config import HParams
from oc_jax.losses import LossInputs, option_critic_loss, q_u_target, take, termination_advantage
from oc_jax.networks import OptionCriticNets
from oc_jax.rollout import Transition

PER_OPTION = ("policy", "termination")  # param groups stacked over options


def make_optimizer(hp: HParams) -> optax.GradientTransformation:
    """Adam(lr) after global-norm clipping; built from traced hyper-parameters inside jit."""
    return optax.chain(optax.clip_by_global_norm(hp.max_grad_norm), optax.adam(hp.lr, eps=1e-5))


def init_opt_state(params: dict, hp: HParams) -> dict:
    tx = make_optimizer(hp)
    state = {k: jax.vmap(tx.init)(params[k]) for k in PER_OPTION}
    state["critic"] = tx.init(params["critic"])
    return state


def _select(mask: jax.Array, new: Any, old: Any) -> Any:
    """Per-option select over a pytree whose leaves have a leading [O] axis."""
    return jax.tree.map(
        lambda n, o: jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o), new, old)


def apply_gradients(params: dict, opt_state: dict, grads: dict, hp: HParams,
                    counts: dict[str, jax.Array]) -> tuple[dict, dict]:
    """One optimizer step; `counts[group]` [O] gates each option's step for per-option groups."""
    tx = make_optimizer(hp)
    new_params, new_state = {}, {}
    for k in PER_OPTION:
        upd, st = jax.vmap(tx.update)(grads[k], opt_state[k], params[k])
        p = optax.apply_updates(params[k], upd)
        has = counts[k] > 0
        new_params[k], new_state[k] = _select(has, p, params[k]), _select(has, st, opt_state[k])
    upd, new_state["critic"] = tx.update(grads["critic"], opt_state["critic"], params["critic"])
    new_params["critic"] = optax.apply_updates(params["critic"], upd)
    return new_params, new_state


def prepare(nets: OptionCriticNets, params: dict, batch: Transition, hp: HParams) -> LossInputs:
    """Flatten [T, N] -> [B] and fix this update's targets with the rollout-time networks."""
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
    target = q_u_target(flat.reward, flat.terminated, flat.option_terminated, flat.next_q,
                        flat.next_beta, flat.option, hp.gamma, hp.deliberation_cost)
    q_old = take(nets.q(params, flat.obs), flat.option)
    return LossInputs(
        obs=flat.obs, next_obs=flat.next_obs, option=flat.option, action=flat.action,
        log_prob=flat.log_prob, terminated=flat.terminated, advantage=target - q_old,
        target=target,
        termination_advantage=termination_advantage(flat.next_q, flat.option, hp.epsilon, hp.eta))


def sgd_step(nets: OptionCriticNets, params: dict, opt_state: dict, mb: LossInputs,
             hp: HParams) -> tuple[dict, dict, dict]:
    """One minibatch: gradients of the summed option-critic loss, then the per-option step."""
    grads, metrics = jax.grad(option_critic_loss, has_aux=True)(params, nets, mb, hp)
    counts = {"policy": metrics.pop("counts"), "termination": metrics.pop("term_counts")}
    params, opt_state = apply_gradients(params, opt_state, grads, hp, counts)
    return params, opt_state, metrics


def update(nets: OptionCriticNets, params: dict, opt_state: dict, batch: Transition, hp: HParams,
           rng: jax.Array, epochs: int, num_minibatches: int) -> tuple[dict, dict, dict]:
    """K epochs x M shuffled minibatches over one horizon of transitions -> (params, opt, metrics)."""
    data = prepare(nets, params, batch, hp)
    n = data.obs.shape[0]

    def epoch(carry, key):
        perm = jax.random.permutation(key, n)
        mbs = jax.tree.map(lambda x: x[perm].reshape((num_minibatches, -1) + x.shape[1:]), data)

        def minibatch(carry, mb):
            p, s = carry
            p, s, m = sgd_step(nets, p, s, mb, hp)
            return (p, s), m

        carry, m = jax.lax.scan(minibatch, carry, mbs)
        return carry, m

    (params, opt_state), metrics = jax.lax.scan(epoch, (params, opt_state),
                                                jax.random.split(rng, epochs))
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["adv/mean"], metrics["adv/std"] = data.advantage.mean(), data.advantage.std()
    metrics["q_u/mean"] = data.target.mean()
    return params, opt_state, metrics
