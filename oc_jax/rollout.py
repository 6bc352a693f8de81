"""Acting: the policy step shared by every env driver, and the on-device `lax.scan` rollout.

The agent's side of one env step is two pure functions, used unchanged by the MJX driver here and by
any host-side driver:

* `act`         -- a_t ~ pi_{w_t}(.|s_t) and its log-prob                 (Algorithm 1, line 6);
* `after_step`  -- on arrival at s_{t+1}: beta_{w_t}(s_{t+1}), Q_Omega(s_{t+1}, .), a sampled
                   termination, and the next option: epsilon-greedy over Q_Omega at the new
                   episode's first state if the episode ended, over Q_Omega(s_{t+1}) if w_t
                   terminated, else w_t                                    (lines 9-14, 4).

`rollout` scans them with `jax.vmap(env.step)` for `rollout_length` steps and returns a `Transition`
pytree [T, N, ...] holding everything the update needs, plus per-step logging (`StepLog`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from oc_jax.envs.base import Env, EnvState
from oc_jax.losses import select_option, take
from oc_jax.networks import OptionCriticNets, gaussian_log_prob


class Transition(NamedTuple):
    """One step for a batch of envs (leading dims [..., N]); what the learner consumes."""

    obs: jax.Array  # [N, D] s_t
    option: jax.Array  # [N] int32 w_t
    action: jax.Array  # [N, A] unclipped Gaussian sample a_t
    log_prob: jax.Array  # [N] log pi_{w_t}(a_t|s_t) at acting time
    reward: jax.Array  # [N] r_t (raw env reward; the deliberation cost is applied in the target)
    terminated: jax.Array  # [N] bool: s_{t+1} is terminal (no bootstrap)
    truncated: jax.Array  # [N] bool: time limit at s_{t+1} (bootstrap from next_obs)
    next_obs: jax.Array  # [N, D] true s_{t+1} (before auto-reset)
    next_q: jax.Array  # [N, O] Q_Omega(s_{t+1}, .) of the acting-time critic
    next_beta: jax.Array  # [N, O] beta_.(s_{t+1}) of the acting-time terminations
    option_terminated: jax.Array  # [N] bool: w_t sampled to terminate at s_{t+1}


class StepLog(NamedTuple):
    """Per-step logging, valid where the flag says so."""

    done: jax.Array  # [N] episode ended at this step
    episode_return: jax.Array  # [N] return of the finished episode (valid where done)
    episode_length: jax.Array  # [N]
    option_ended: jax.Array  # [N] w_t ended (terminated or episode over)
    option_duration: jax.Array  # [N] its duration in steps (valid where option_ended)


@struct.dataclass
class ActorState:
    """What the acting loop carries between steps, per env ([N] leading)."""

    env_state: EnvState
    option: jax.Array  # [N] int32 current option
    option_steps: jax.Array  # [N] int32 steps the current option has run


def act(nets: OptionCriticNets, params: dict, obs: jax.Array, option: jax.Array,
        rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    """a ~ N(mu_w(s), sigma_w): obs [N, D], option [N] -> (action [N, A], log_prob [N])."""
    mean, log_std = nets.pi(params, obs)  # [N, O, A], [O, A]
    mean = jnp.take_along_axis(mean, option[:, None, None], axis=1)[:, 0]
    log_std = log_std[option]
    action = mean + jnp.exp(log_std) * jax.random.normal(rng, mean.shape)
    return action, gaussian_log_prob(action, mean, log_std)


def after_step(nets: OptionCriticNets, params: dict, epsilon: jax.Array, option: jax.Array,
               next_obs: jax.Array, reset_obs: jax.Array, done: jax.Array,
               rng: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Termination and next option on arrival at s_{t+1}.

    next_obs [N, D] is the true s_{t+1}; reset_obs [N, D] the observation the env continues from
    (== next_obs unless done). Returns (option_terminated [N] bool, next_option [N], next_q [N, O],
    next_beta [N, O]).
    """
    k_term, k_opt = jax.random.split(rng)
    next_q = nets.q(params, next_obs)
    next_beta = nets.beta(params, next_obs)
    terminated = jax.random.uniform(k_term, option.shape) < take(next_beta, option)
    q_choose = jnp.where(done[:, None], nets.q(params, reset_obs), next_q)
    new_option = select_option(k_opt, q_choose, epsilon)
    next_option = jnp.where(done | terminated, new_option, option)
    return terminated, next_option, next_q, next_beta


def init_actor(nets: OptionCriticNets, params: dict, env_state: EnvState, epsilon: jax.Array,
               rng: jax.Array) -> ActorState:
    """Pick the first options epsilon-greedily over Q_Omega(s_0, .) (Algorithm 1, line 4)."""
    option = select_option(rng, nets.q(params, env_state.obs), epsilon)
    return ActorState(env_state, option, jnp.zeros_like(option))


def clip_action(env: Env, action: jax.Array) -> jax.Array:
    return jnp.clip(action, env.action_low, env.action_high)


def rollout(env: Env, nets: OptionCriticNets, params: dict, epsilon: jax.Array,
            actor: ActorState, rng: jax.Array,
            length: int) -> tuple[ActorState, Transition, StepLog]:
    """Run `length` steps of all envs with fixed params: -> (actor, Transition [T, N], StepLog)."""
    step_env = jax.vmap(env.step)

    def one_step(actor: ActorState, key: jax.Array):
        k_act, k_after = jax.random.split(key)
        s = actor.env_state
        action, log_prob = act(nets, params, s.obs, actor.option, k_act)
        s2 = step_env(s, clip_action(env, action))
        done = s2.terminated | s2.truncated
        opt_term, next_option, next_q, next_beta = after_step(
            nets, params, epsilon, actor.option, s2.final_obs, s2.obs, done, k_after)
        tr = Transition(obs=s.obs, option=actor.option, action=action, log_prob=log_prob,
                        reward=s2.reward, terminated=s2.terminated, truncated=s2.truncated,
                        next_obs=s2.final_obs, next_q=next_q, next_beta=next_beta,
                        option_terminated=opt_term & ~done)
        ended = opt_term | done
        steps = actor.option_steps + 1
        log = StepLog(done=done, episode_return=s2.info["episode_return"],
                      episode_length=s2.info["episode_length"], option_ended=ended,
                      option_duration=steps)
        new_actor = ActorState(s2, next_option, jnp.where(ended, 0, steps))
        return new_actor, (tr, log)

    actor, (transitions, logs) = jax.lax.scan(one_step, actor, jax.random.split(rng, length))
    return actor, transitions, logs
