"""Acting: the policy step shared by every env driver, and the on-device `lax.scan` rollout.

The agent's side of one env step is two pure functions, used unchanged by the MJX driver here and by
any host-side driver:

* `act`         -- a_t ~ pi_{w_t}(.|s_t) and its log-prob                 (Algorithm 1, line 6);
* `arrive`      -- on arrival at s_{t+1}, from the env's raw outputs: the observation/reward
                   normalisers (normalize.py), then `after_step`: beta_{w_t}(s_{t+1}),
                   Q_Omega(s_{t+1}, .), a sampled termination, and the next option -- drawn from
                   the policy over options (epsilon-greedy over Q_Omega, or the learned softmax) at
                   the new episode's first state if the episode ended, at s_{t+1} if w_t
                   terminated, else w_t                                    (lines 9-14, 4).

`rollout` scans them with `jax.vmap(env.step)` for `rollout_length` steps and returns a `Transition`
pytree [T, N, ...] holding everything the update needs, plus per-step logging (`StepLog`).
Observations in a `Transition` are the agent's view (normalised when `normalize_obs` is on).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from oc_jax.core.config import HParams
from oc_jax.core.losses import policy_logits, sample_option, select_option, take
from oc_jax.core.networks import OptionCriticNets, gaussian_log_prob
from oc_jax.core.normalize import NormState, init_norm, normalize_obs, scale_reward, update_obs
from oc_jax.envs.base import Env, EnvState


class Transition(NamedTuple):
    """One step for a batch of envs (leading dims [..., N]); what the learner consumes."""

    obs: jax.Array  # [N, D] s_t
    option: jax.Array  # [N] int32 w_t
    action: jax.Array  # [N, A] unclipped Gaussian sample a_t
    log_prob: jax.Array  # [N] log pi_{w_t}(a_t|s_t) at acting time
    reward: jax.Array  # [N] r_t (env reward, scaled if normalize_reward; the deliberation cost is
    #                    applied in the target)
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
    obs: jax.Array  # [N, D] the agent's view of env_state.obs (normalised when switched on)
    option: jax.Array  # [N] int32 current option
    option_steps: jax.Array  # [N] int32 steps the current option has run
    norm: NormState  # observation / reward normaliser statistics


def act(nets: OptionCriticNets, params: dict, obs: jax.Array, option: jax.Array,
        rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    """a ~ N(mu_w(s), sigma_w): obs [N, D], option [N] -> (action [N, A], log_prob [N])."""
    mean, log_std = nets.pi(params, obs)  # [N, O, A], [O, A]
    mean = jnp.take_along_axis(mean, option[:, None, None], axis=1)[:, 0]
    log_std = log_std[option]
    action = mean + jnp.exp(log_std) * jax.random.normal(rng, mean.shape)
    return action, gaussian_log_prob(action, mean, log_std)


def choose_option(nets: OptionCriticNets, params: dict, obs: jax.Array, q: jax.Array,
                  epsilon: jax.Array, rng: jax.Array, active: jax.Array | None = None) -> jax.Array:
    """w ~ pi_Omega(.|s): epsilon-greedy over q [N, O], or the learned softmax at obs [N, D], each
    reweighted by the interest functions when they are on (`losses.policy_logits`); only the
    `active` options [O] (`nets.active(hp)`; None: all) can be chosen."""
    logits = policy_logits(nets, params, obs, q, epsilon, active)
    if logits is None:
        return select_option(rng, q, epsilon, active)
    return sample_option(rng, logits, active)


def after_step(nets: OptionCriticNets, params: dict, hp: HParams, option: jax.Array,
               next_obs: jax.Array, reset_obs: jax.Array, done: jax.Array,
               rng: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Termination and next option on arrival at s_{t+1} (observations as the agent sees them).

    next_obs [N, D] is the true s_{t+1}; reset_obs [N, D] the observation the env continues from
    (== next_obs unless done). Returns (option_terminated [N] bool, next_option [N], next_q [N, O],
    next_beta [N, O]).
    """
    k_term, k_opt = jax.random.split(rng)
    next_q = nets.q(params, next_obs)
    next_beta = nets.beta(params, next_obs)
    terminated = jax.random.uniform(k_term, option.shape) < take(next_beta, option)
    choose_obs = jnp.where(done[:, None], reset_obs, next_obs)
    q_choose = jnp.where(done[:, None], nets.q(params, reset_obs), next_q)
    new_option = choose_option(nets, params, choose_obs, q_choose, hp.epsilon, k_opt, nets.active(hp))
    next_option = jnp.where(done | terminated, new_option, option)
    return terminated, next_option, next_q, next_beta


class Arrival(NamedTuple):
    """The agent's side of arriving at s_{t+1} (all [N, ...])."""

    next_obs: jax.Array  # agent's view of the true s_{t+1}
    obs: jax.Array  # agent's view of the observation the env continues from
    reward: jax.Array  # the learner's reward
    option_terminated: jax.Array  # bool, w_t terminated at s_{t+1} (episode not over)
    next_option: jax.Array
    next_q: jax.Array  # [N, O]
    next_beta: jax.Array  # [N, O]


def arrive(nets: OptionCriticNets, params: dict, hp: HParams, norm: NormState, option: jax.Array,
           final_obs: jax.Array, reset_obs: jax.Array, reward: jax.Array, done: jax.Array,
           rng: jax.Array, learn_stats: bool = True) -> tuple[NormState, Arrival]:
    """From the env's raw outputs of one step (final_obs: true s_{t+1} [N, D]; reset_obs: the
    observation the env continues from; reward, done [N]) to the agent's arrival: normalisers
    updated (normalize.py), then `after_step`. Used by every env driver. learn_stats=False
    (evaluation) keeps the normaliser statistics frozen, like SB3's VecNormalize(training=False)."""
    if learn_stats:
        norm = update_obs(norm, reset_obs)
    next_in, obs_in = normalize_obs(norm, final_obs, hp), normalize_obs(norm, reset_obs, hp)
    learned, reward_in = scale_reward(norm, reward, done, hp)
    opt_term, next_option, next_q, next_beta = after_step(nets, params, hp, option, next_in, obs_in,
                                                          done, rng)
    arrival = Arrival(next_in, obs_in, reward_in, opt_term & ~done, next_option, next_q, next_beta)
    return (learned if learn_stats else norm), arrival


def first_observation(hp: HParams, raw_obs: jax.Array) -> tuple[NormState, jax.Array]:
    """Normaliser initialised with the first observations [N, D] -> (state, agent's view)."""
    norm = update_obs(init_norm(raw_obs.shape[-1], raw_obs.shape[0]), raw_obs)
    return norm, normalize_obs(norm, raw_obs, hp)


def init_actor(nets: OptionCriticNets, params: dict, env_state: EnvState, hp: HParams,
               rng: jax.Array) -> ActorState:
    """Pick the first options from pi_Omega at s_0 (Algorithm 1, line 4)."""
    norm, obs = first_observation(hp, env_state.obs)
    option = choose_option(nets, params, obs, nets.q(params, obs), hp.epsilon, rng, nets.active(hp))
    return ActorState(env_state, obs, option, jnp.zeros_like(option), norm)


def clip_action(env: Env, action: jax.Array) -> jax.Array:
    return jnp.clip(action, env.action_low, env.action_high)


def rollout(env: Env, nets: OptionCriticNets, params: dict, hp: HParams, actor: ActorState,
            rng: jax.Array, length: int, learn_stats: bool = True
            ) -> tuple[ActorState, Transition, StepLog]:
    """Run `length` steps of all envs with fixed params: -> (actor, Transition [T, N], StepLog).
    learn_stats=False freezes the normaliser statistics (evaluation)."""
    step_env = jax.vmap(env.step)

    def one_step(actor: ActorState, key: jax.Array):
        k_act, k_after = jax.random.split(key)
        action, log_prob = act(nets, params, actor.obs, actor.option, k_act)
        s2 = step_env(actor.env_state, clip_action(env, action))
        done = s2.terminated | s2.truncated
        norm, arr = arrive(nets, params, hp, actor.norm, actor.option, s2.final_obs, s2.obs,
                           s2.reward, done, k_after, learn_stats)
        tr = Transition(obs=actor.obs, option=actor.option, action=action, log_prob=log_prob,
                        reward=arr.reward, terminated=s2.terminated, truncated=s2.truncated,
                        next_obs=arr.next_obs, next_q=arr.next_q, next_beta=arr.next_beta,
                        option_terminated=arr.option_terminated)
        ended = arr.option_terminated | done
        steps = actor.option_steps + 1
        log = StepLog(done=done, episode_return=s2.info["episode_return"],
                      episode_length=s2.info["episode_length"], option_ended=ended,
                      option_duration=steps)
        new_actor = ActorState(s2, arr.obs, arr.next_option, jnp.where(ended, 0, steps), norm)
        return new_actor, (tr, log)

    actor = actor.replace(env_state=jax.vmap(env.begin_rollout)(actor.env_state))  # reset_pool
    actor, (transitions, logs) = jax.lax.scan(one_step, actor, jax.random.split(rng, length))
    return actor, transitions, logs
