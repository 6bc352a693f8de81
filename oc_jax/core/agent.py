"""The agent as a value, and the one policy that acts for training, losses, evaluation and rendering.

An `Agent` is what a trained run leaves behind, and all that acting needs: the networks (static),
one seed's parameters and its observation normaliser statistics; the option width is the networks'.
It is a pytree (the parameters and statistics are its leaves), restored from a checkpoint with no
env built and no program compiled (oc_jax/run/checkpoint.py `read_agent`, oc_jax/report/agent.py
`load_agent`).

`make_policy(nets, deterministic)` (brax's `make_inference_fn(nets)(params, deterministic)`) is the
policy of Algorithm 1 as pure functions of the parameters:

* `act(params, obs, option, rng)`   -- a_t ~ pi_{w_t}(.|s_t) and its log-prob (line 6); the mean
                                       action when deterministic;
* `choose(params, obs, q, epsilon, rng, active)` -- w ~ pi_Omega(.|s) (lines 4, 13): epsilon-greedy
                                       over Q_Omega or the learned softmax (oc_jax/core/selection.py);
                                       the greedy option (argmax of Q_Omega, or of the logits) when
                                       deterministic;
* `probs(params, obs, q, epsilon, active)` -- pi_Omega(.|s) of that choice (one-hot when
                                       deterministic).

The rollout (oc_jax/core/rollout.py) acts with it, the losses take the log-prob of the same pi_w
(`OptionCriticNets.pi_w`, the one gather of an option's Gaussian), evaluation and rendering pass
`deterministic` instead of editing parameters. `start` is the one actor init: the first options at
s_0 from normaliser statistics that start at the first observations (training) or are the agent's
own (evaluation, the per-env discounted returns restarted). `act_once` is one step for a caller
outside the compiled rollout (docs/api.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from oc_jax.core.config import HParams
from oc_jax.core.networks import OptionCriticNets, gaussian_log_prob
from oc_jax.core.normalize import NormState, init_norm, normalize_obs, update_obs
from oc_jax.core.selection import (
    choose_option,
    floored_beta,
    mask_options,
    option_probs,
    policy_logits,
    take,
)
from oc_jax.envs.base import EnvState


@struct.dataclass
class Agent:
    """One seed's trained agent: parameters and observation normaliser statistics (the leaves) and
    the networks they belong to (static)."""

    params: dict
    norm: NormState
    nets: OptionCriticNets = struct.field(pytree_node=False)

    @property
    def option_width(self) -> int:
        """Width of the option axis (max_options when padded)."""
        return self.nets.option_width

    @property
    def observation_size(self) -> int:
        return int(self.norm.obs.mean.shape[-1])

    @property
    def action_size(self) -> int:
        return int(self.params["policy"]["params"]["log_std"].shape[-1])


class Policy(NamedTuple):
    """pi_Omega and the intra-option policies of one set of networks (see the module docstring)."""

    deterministic: bool
    act: Callable[..., tuple[jax.Array, jax.Array]]
    choose: Callable[..., jax.Array]
    probs: Callable[..., jax.Array]


def make_policy(nets: OptionCriticNets, deterministic: bool = False) -> Policy:
    """The policy of `nets` as pure functions of the parameters; `deterministic`: the mean action
    and the greedy option (terminations are still drawn from beta by the caller)."""

    def act(params: dict, obs: jax.Array, option: jax.Array,
            rng: jax.Array) -> tuple[jax.Array, jax.Array]:
        """obs [N, D], option [N] -> (action [N, A], log_prob [N])."""
        mean, log_std = nets.pi_w(params, obs, option)  # [N, A] each
        if deterministic:
            return mean, gaussian_log_prob(mean, mean, log_std)
        action = mean + jnp.exp(log_std) * jax.random.normal(rng, mean.shape)
        return action, gaussian_log_prob(action, mean, log_std)

    def greedy(params: dict, obs: jax.Array, q: jax.Array, epsilon: jax.Array,
               active: jax.Array | None) -> jax.Array:
        logits = policy_logits(nets, params, obs, q, jnp.zeros_like(epsilon), active)
        return jnp.argmax(mask_options(q if logits is None else logits, active), axis=-1
                          ).astype(jnp.int32)

    def choose(params: dict, obs: jax.Array, q: jax.Array, epsilon: jax.Array, rng: jax.Array,
               active: jax.Array | None = None) -> jax.Array:
        """obs [N, D], q [N, O] -> option [N] int32."""
        if deterministic:
            return greedy(params, obs, q, epsilon, active)
        return choose_option(nets, params, obs, q, epsilon, rng, active)

    def probs(params: dict, obs: jax.Array, q: jax.Array, epsilon: jax.Array,
              active: jax.Array | None = None) -> jax.Array:
        """obs [..., D], q [..., O] -> pi_Omega(.|s) [..., O]."""
        if deterministic:
            flat = greedy(params, obs.reshape(-1, obs.shape[-1]), q.reshape(-1, q.shape[-1]),
                          epsilon, active)
            return jax.nn.one_hot(flat, q.shape[-1]).reshape(q.shape)
        return option_probs(nets, params, obs, q, epsilon, active)

    return Policy(deterministic, act, choose, probs)


@struct.dataclass
class ActorState:
    """What the acting loop carries between steps, per env ([N] leading)."""

    env_state: EnvState
    obs: jax.Array  # [N, D] the agent's view of env_state.obs (normalised when switched on)
    option: jax.Array  # [N] int32 current option
    option_steps: jax.Array  # [N] int32 steps the current option has run
    norm: NormState  # observation / reward normaliser statistics


def first_observation(hp: HParams, raw_obs: jax.Array) -> tuple[NormState, jax.Array]:
    """Normaliser initialised with the first observations [N, D] -> (state, agent's view)."""
    norm = update_obs(init_norm(raw_obs.shape[-1], raw_obs.shape[0]), raw_obs)
    return norm, normalize_obs(norm, raw_obs, hp)


def start(policy: Policy, nets: OptionCriticNets, params: dict, env_state: EnvState, hp: HParams,
          rng: jax.Array, norm: NormState | None = None) -> ActorState:
    """The actor at s_0 of N envs (env_state [N]), its first options drawn from pi_Omega (Algorithm
    1, line 4). norm None (training): statistics started from the first observations; else the
    agent's saved statistics, the per-env discounted returns restarted at 0 (evaluation)."""
    if norm is None:
        norm, obs = first_observation(hp, env_state.obs)
    else:
        norm = norm.replace(discounted_return=jnp.zeros(env_state.obs.shape[:1], jnp.float32))
        obs = normalize_obs(norm, env_state.obs, hp)
    option = policy.choose(params, obs, nets.q(params, obs), hp.epsilon, rng, nets.active(hp))
    return ActorState(env_state, obs, option, jnp.zeros_like(option), norm)


def act_once(agent: Agent, hp: HParams, raw_obs: jax.Array, option: jax.Array, rng: jax.Array,
             deterministic: bool = True) -> tuple[jax.Array, jax.Array]:
    """One step of `agent` for a caller stepping its own env: raw_obs [N, D], option [N] (the
    running option; -1 where none runs yet, e.g. at an episode's start) -> (action [N, A] in the
    agent's unclipped [-1, 1] scale, option [N] now running). The observation is normalised with
    the agent's statistics; where no option runs or beta_w(s) fires, pi_Omega picks a new one."""
    policy = make_policy(agent.nets, deterministic)
    k_term, k_opt, k_act = jax.random.split(rng, 3)
    obs = normalize_obs(agent.norm, raw_obs, hp)
    q = agent.nets.q(agent.params, obs)
    beta = agent.nets.beta(agent.params, obs)
    if agent.nets.termination is not None:  # as acting does (`selection.after_step`)
        beta = floored_beta(beta, hp.beta_floor)
    ends = jax.random.uniform(k_term, option.shape) < take(beta, jnp.maximum(option, 0))
    new = policy.choose(agent.params, obs, q, hp.epsilon, k_opt, agent.nets.active(hp))
    option = jnp.where((option < 0) | ends, new, option).astype(jnp.int32)
    action, _ = policy.act(agent.params, obs, option, k_act)
    return action, option
