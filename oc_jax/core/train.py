"""`make_train(config)`: the pure, jittable training program (PureJaxRL's model).

    trainer = make_train(config)
    state, metrics = jax.jit(trainer.train)(rng, config.hparams())          # one seed
    jax.jit(jax.vmap(trainer.train, in_axes=(0, None)))(rngs, hp)            # seeds vmapped
    jax.jit(jax.vmap(trainer.train))(rngs, hp_batch)                         # and hyper-parameters

The static part of the config (shapes, epochs, network sizes) is closed over; the traced part
(`HParams`) and the key are arguments, so seeds and lr/epsilon/eta/... vmap through one program.
The shell's drivers (oc_jax/run/drivers.py, driven by oc_jax/run/loop.py) call `init` once, then
repeatedly either `train_chunk` (device envs: `chunk_iterations` updates per compiled call, vmapped
over seeds) or `iteration` (host envs: one update per call, oc_jax/run/host_train.py); shapes are
fixed, so each is compiled once, and metrics are observed between calls. Metrics are per update
([iterations] per seed).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from oc_jax.core.agent import ActorState, make_policy, start
from oc_jax.core.analysis import option_diagnostics, option_stats
from oc_jax.core.config import Config, HParams
from oc_jax.core.learner import init_opt_state, update
from oc_jax.core.networks import OptionCriticNets, networks_for
from oc_jax.core.rollout import StepLog, Transition, rollout
from oc_jax.core.selection import option_probs
from oc_jax.envs import Env, make_env


@struct.dataclass
class TrainState:
    params: dict
    opt_state: dict
    actor: ActorState  # env states [N] and current options
    rng: jax.Array
    env_steps: jax.Array  # int32, env steps taken so far (this seed)
    iteration: jax.Array  # int32, updates done so far


def _masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of x where mask (NaN when the mask is empty, e.g. no episode finished)."""
    m = mask.astype(jnp.float32)
    return jnp.where(m.sum() > 0, (x * m).sum() / jnp.maximum(m.sum(), 1.0), jnp.nan)


def rollout_metrics(tr: Transition, log: StepLog, option_width: int, probs: jax.Array,
                    num_options: jax.Array | None = None, next_option: jax.Array | None = None,
                    active: jax.Array | None = None) -> dict[str, jax.Array]:
    """Scalars, [O] and [O, B] arrays summarising one horizon of acting: episode statistics, and
    the option statistics of `oc_jax.core.analysis.option_stats` (usage, durations and their histogram,
    termination probability by option, switch rate, option-policy entropy, collapse).

    probs [T, N, O]: pi_Omega(.|s_{t+1}) of the acting policy over options
    (`selection.option_probs(nets, params, tr.next_obs, tr.next_q, hp.epsilon)`). option_width is the
    width of the option axis; num_options (traced) the options in play when it is padded.
    next_option [T, N] (w_{t+1}; config `diagnostics`): adds `analysis.option_diagnostics`, with
    active [O] the padded option mask (None: all).
    """
    done = tr.terminated | tr.truncated
    stats = option_stats(tr.option, log.option_ended, log.option_duration, tr.option_terminated,
                         done, tr.next_beta, probs, option_width, num_options=num_options)
    if next_option is not None:
        stats.update(option_diagnostics(tr.option, next_option, tr.option_terminated, done,
                                        tr.next_q, tr.next_beta, probs, option_width, active))
    return {
        "episode_return": _masked_mean(log.episode_return, log.done),
        "episode_length": _masked_mean(log.episode_length.astype(jnp.float32), log.done),
        "episodes": log.done.sum(),
        **stats,
        "reward_mean": tr.reward.mean(),
    }


def lr_schedule(config: Config, hp: HParams, iteration: jax.Array) -> jax.Array:
    """lr multiplier of update `iteration` (0-based): 1, or linear to 0 with `anneal_lr` (CleanRL)."""
    frac = 1.0 - jnp.asarray(iteration, jnp.float32) / config.num_iterations
    return jnp.where(hp.anneal_lr, frac, 1.0)


def eta_schedule(config: Config, hp: HParams, iteration: jax.Array) -> jax.Array:
    """The termination margin eta of eq. (2) at update `iteration` (0-based): eta, or with
    `anneal_eta` eta (1 - iteration / updates), linear to 0 like `lr_schedule`. Early on eta keeps
    options from switching every step; late in a run it is what drives every option's beta toward
    0 (docs/options.md, the diagnosis: Q - V + eta is nearly all eta), so annealing it hands eq. (2)
    back to Q_Omega - V_Omega. Off, the result is hp.eta itself (bit for bit)."""
    frac = 1.0 - jnp.asarray(iteration, jnp.float32) / config.num_iterations
    return jnp.where(hp.anneal_eta, hp.eta * frac, hp.eta)


class Trainer(NamedTuple):
    config: Config
    env: Env
    nets: OptionCriticNets
    init: Callable[[jax.Array, HParams], TrainState]
    iteration: Callable[[TrainState, HParams], tuple[TrainState, dict]]
    iteration_rollout: Callable[[TrainState, HParams], tuple[TrainState, dict, tuple]]
    train_chunk: Callable[[TrainState, HParams], tuple[TrainState, dict]]
    train: Callable[[jax.Array, HParams], tuple[TrainState, dict]]


def make_train(config: Config, env: Env | None = None) -> Trainer:
    """Build the pure training functions for `config` (env from the registry unless given)."""
    env = env if env is not None else make_env(config.env, config.episode_length, config.reset_pool,
                                                    config.physics)
    nets = networks_for(config, env.action_size)
    policy = make_policy(nets)
    n_envs, t_len = config.num_envs, config.rollout_length

    def init(rng: jax.Array, hp: HParams) -> TrainState:
        k_params, k_env, k_opt, rng = jax.random.split(rng, 4)
        params = nets.init(k_params, env.observation_size, hp.num_options)
        env_state = env.reset_batch(k_env, n_envs)
        actor = start(policy, nets, params, env_state, hp, k_opt)  # Algorithm 1, line 4
        return TrainState(params=params, opt_state=init_opt_state(params, hp), actor=actor,
                          rng=rng, env_steps=jnp.zeros((), jnp.int32),
                          iteration=jnp.zeros((), jnp.int32))

    def iteration(state: TrainState, hp: HParams) -> tuple[TrainState, dict]:
        state, metrics, _ = iteration_rollout(state, hp)
        return state, metrics

    def iteration_rollout(state: TrainState, hp: HParams
                          ) -> tuple[TrainState, dict, tuple[Transition, StepLog]]:
        """`iteration`, also returning its rollout (Transition [T, N], StepLog [T, N])."""
        rng, k_roll, k_upd = jax.random.split(state.rng, 3)
        actor, tr, log = rollout(env, nets, state.params, hp, state.actor, k_roll, t_len)
        active = nets.active(hp)  # [O] options in play (None: all)
        probs = option_probs(nets, state.params, tr.next_obs, tr.next_q, hp.epsilon, active)
        hp_update = hp.replace(eta=eta_schedule(config, hp, state.iteration))  # anneal_eta
        params, opt_state, upd_metrics = update(
            nets, state.params, state.opt_state, tr, hp_update, k_upd, config.update_epochs,
            config.num_minibatches, config.advantage, lr_schedule(config, hp, state.iteration),
            config.diagnostics)
        state = TrainState(params=params, opt_state=opt_state, actor=actor, rng=rng,
                           env_steps=state.env_steps + config.horizon,
                           iteration=state.iteration + 1)
        num_options = None if active is None else hp.num_options
        next_option = (jnp.concatenate([tr.option[1:], actor.option[None]])
                       if config.diagnostics else None)  # w_{t+1}: the last one is the actor's
        metrics = {**rollout_metrics(tr, log, config.option_width, probs, num_options, next_option,
                                     active), **upd_metrics,
                   **env.episode_metrics(log.info, log.done), "env_steps": state.env_steps}
        return state, metrics, (tr, log)

    def run(state: TrainState, hp: HParams, n: int) -> tuple[TrainState, dict]:
        return jax.lax.scan(lambda s, _: iteration(s, hp), state, None, length=n)

    def train_chunk(state: TrainState, hp: HParams) -> tuple[TrainState, dict]:
        return run(state, hp, config.chunk_iterations)

    def train(rng: jax.Array, hp: HParams) -> tuple[TrainState, dict]:
        return run(init(rng, hp), hp, config.num_iterations)

    return Trainer(config, env, nets, init, iteration, iteration_rollout, train_chunk, train)


def seed_keys(seed: int, num_seeds: int) -> jax.Array:
    """Keys of seeds seed, seed+1, ...: seed s gets the same key alone or inside a sweep."""
    return jax.vmap(jax.random.PRNGKey)(jnp.arange(seed, seed + num_seeds))
