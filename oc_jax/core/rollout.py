"""Acting: the one rollout every env runs through, for training and evaluation alike.

One env step of the agent is two pure functions:

* `Policy.act`  -- a_t ~ pi_{w_t}(.|s_t) and its log-prob (oc_jax/core/agent.py; Algorithm 1,
                   line 6);
* `arrive`      -- on arrival at s_{t+1}, from the env's raw outputs: the observation/reward
                   normalisers (normalize.py), then `selection.after_step`: beta_{w_t}(s_{t+1}),
                   Q_Omega(s_{t+1}, .), a sampled termination, and the next option -- drawn from
                   the policy over options (epsilon-greedy over Q_Omega, or the learned softmax) at
                   the new episode's first state if the episode ended, at s_{t+1} if w_t
                   terminated, else w_t                                    (lines 9-14, 4).

`rollout` scans them with `env.step_batch` for `rollout_length` steps and returns a `Transition`
pytree [T, N, ...] holding everything the update needs, plus per-step logging (`StepLog`). For
MJX and the other JAX envs `step_batch` is `jax.vmap(env.step)`; for gymnasium and PyFlyt envs
it is one ordered callback into the host env pool (oc_jax/envs/host_env.py), so the option
bookkeeping here is the only copy. Observations in a `Transition` are the agent's view
(normalised when `normalize_obs` is on).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from oc_jax.core.agent import ActorState, Policy, make_policy
from oc_jax.core.config import HParams
from oc_jax.core.networks import OptionCriticNets
from oc_jax.core.normalize import NormState, normalize_obs, scale_reward, update_obs
from oc_jax.core.selection import after_step
from oc_jax.envs.base import Env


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
    info: dict = {}  # {key: [N]} the env's `log_info_keys` (host envs: crashes, episode info)


class Arrival(NamedTuple):
    """The agent's side of arriving at s_{t+1} (all [N, ...])."""

    next_obs: jax.Array  # agent's view of the true s_{t+1}
    obs: jax.Array  # agent's view of the observation the env continues from
    reward: jax.Array  # the learner's reward
    option_terminated: jax.Array  # bool, w_t terminated at s_{t+1} (episode not over)
    next_option: jax.Array
    next_q: jax.Array  # [N, O]
    next_beta: jax.Array  # [N, O]


def arrive(policy: Policy, nets: OptionCriticNets, params: dict, hp: HParams, norm: NormState,
           option: jax.Array, final_obs: jax.Array, reset_obs: jax.Array, reward: jax.Array,
           done: jax.Array, rng: jax.Array, learn_stats: bool = True) -> tuple[NormState, Arrival]:
    """From the env's raw outputs of one step (final_obs: true s_{t+1} [N, D]; reset_obs: the
    observation the env continues from; reward, done [N]) to the agent's arrival: normalisers
    updated (normalize.py), then `after_step`. Used by `rollout` (every env). learn_stats=False
    (evaluation) keeps the normaliser statistics frozen, like SB3's VecNormalize(training=False)."""
    if learn_stats:
        norm = update_obs(norm, reset_obs)
    next_in, obs_in = normalize_obs(norm, final_obs, hp), normalize_obs(norm, reset_obs, hp)
    learned, reward_in = scale_reward(norm, reward, done, hp)
    opt_term, next_option, next_q, next_beta = after_step(nets, params, hp, option, next_in, obs_in,
                                                          done, rng, policy.choose)
    arrival = Arrival(next_in, obs_in, reward_in, opt_term & ~done, next_option, next_q, next_beta)
    return (learned if learn_stats else norm), arrival


def clip_action(env: Env, action: jax.Array) -> jax.Array:
    return jnp.clip(action, env.action_low, env.action_high)


def rollout(env: Env, nets: OptionCriticNets, params: dict, hp: HParams, actor: ActorState,
            rng: jax.Array, length: int, learn_stats: bool = True, deterministic: bool = False
            ) -> tuple[ActorState, Transition, StepLog]:
    """Run `length` steps of all envs with fixed params: -> (actor, Transition [T, N], StepLog).
    learn_stats=False freezes the normaliser statistics, deterministic=True acts with the mean
    action and the greedy option (`agent.make_policy`; evaluation)."""
    step_env = env.step_batch
    policy = make_policy(nets, deterministic)

    def one_step(actor: ActorState, key: jax.Array):
        k_act, k_after = jax.random.split(key)
        action, log_prob = policy.act(params, actor.obs, actor.option, k_act)
        s2 = step_env(actor.env_state, clip_action(env, action))
        done = s2.terminated | s2.truncated
        norm, arr = arrive(policy, nets, params, hp, actor.norm, actor.option, s2.final_obs, s2.obs,
                           s2.reward, done, k_after, learn_stats)
        tr = Transition(obs=actor.obs, option=actor.option, action=action, log_prob=log_prob,
                        reward=arr.reward, terminated=s2.terminated, truncated=s2.truncated,
                        next_obs=arr.next_obs, next_q=arr.next_q, next_beta=arr.next_beta,
                        option_terminated=arr.option_terminated)
        ended = arr.option_terminated | done
        steps = actor.option_steps + 1
        log = StepLog(done=done, episode_return=s2.info["episode_return"],
                      episode_length=s2.info["episode_length"], option_ended=ended,
                      option_duration=steps, info={k: s2.info[k] for k in env.log_info_keys})
        new_actor = ActorState(s2, arr.obs, arr.next_option, jnp.where(ended, 0, steps), norm)
        return new_actor, (tr, log)

    actor = actor.replace(env_state=env.begin_rollout_batch(actor.env_state))  # reset_pool
    actor, (transitions, logs) = jax.lax.scan(one_step, actor, jax.random.split(rng, length))
    return actor, transitions, logs
