"""A saved agent: one seed's `oc_jax.core.agent.Agent` read from a run folder, with its config.

`load_agent(run_dir)` reads the agent part of the run's last checkpoint (`checkpoint.read_agent`:
parameters and observation normaliser statistics, the same for every driver) and its
`config.yaml`; no env is built and no program compiled. A checkpoint written before the agent part
existed is read by the legacy reader, `legacy_agent_part`: by position from its whole state
(`checkpoint.read_leaves`: the device driver's `TrainState`, the host driver's learner), its layout
taken from the networks' structure.
`with_env` points the agent at another env or engine with the same observation and action sizes
(`oc-jax eval --env / --physics`). `EvalError` is the one-line error of everything evaluation
refuses (no config, no checkpoint, unknown agent seed, other sizes, ...).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from oc_jax.core.agent import Agent
from oc_jax.core.config import Config
from oc_jax.core.networks import OptionCriticNets, networks_for
from oc_jax.core.normalize import NormState, init_norm
from oc_jax.envs.base import Env
from oc_jax.envs.registry import ENV_CHECKS, check_config, env_allowed, env_sizes, is_host_env, make_env
from oc_jax.run import checkpoint
from oc_jax.run.preflight import check_run_dir


class EvalError(ValueError):
    """The run folder cannot be evaluated (no config, no checkpoint, unknown agent seed, ...)."""


class SavedAgent(NamedTuple):
    config: Config
    agent: Agent  # the networks, one seed's parameters (no seed axis) and normaliser statistics
    seed: int  # the training seed this agent belongs to
    checkpoint: dict  # the checkpoint's meta (chunk, env_steps, ...)
    env: Env | None = None  # a device env to evaluate in (None: `eval_env` builds the config's)

    @property
    def nets(self) -> OptionCriticNets:
        return self.agent.nets

    @property
    def params(self) -> dict:
        return self.agent.params

    @property
    def norm(self) -> NormState:
        return self.agent.norm


def load_agent(run_dir: str | Path, agent_seed: int | None = None) -> SavedAgent:
    """Config and agent of one trained seed (default: the run's first) from RUN_DIR."""
    run_dir = Path(run_dir)
    config = check_run_dir(run_dir, error=EvalError)
    i = seed_index(config, agent_seed)
    agent_seed = config.seed + i
    part, meta = checkpoint.read_agent(run_dir)
    if part is None:  # written before checkpoints had an agent part
        params, norm_dict, meta = legacy_agent_part(run_dir, config)
    else:
        params, norm_dict = part["params"], part["norm"]
    params = jax.tree.map(lambda x: jnp.asarray(x[i]), params)
    norm_dict = jax.tree.map(lambda x: np.asarray(x[i]), norm_dict)
    template = init_norm(int(norm_dict["obs"]["mean"].shape[-1]),
                         int(norm_dict["discounted_return"].shape[-1]))
    norm = jax.tree.map(jnp.asarray, serialization.from_state_dict(template, norm_dict))
    nets = networks_for(config, action_size_of(params))
    return SavedAgent(config, Agent(params, norm, nets), agent_seed, meta)


def seed_index(config: Config, agent_seed: int | None) -> int:
    """Which of the run's seeds `agent_seed` is (None: its first): `--agent` names one of the seeds
    the run trained, else EvalError."""
    if agent_seed is None:
        return 0
    seeds = list(range(config.seed, config.seed + config.num_seeds))
    if agent_seed not in seeds:
        raise EvalError(f"--agent {agent_seed}: must be one of the run's seeds {seeds[0]}..{seeds[-1]}")
    return seeds.index(agent_seed)


def action_size_of(params: dict) -> int:
    """The action size of the networks `params` belong to (the policies' log-std [O, A])."""
    return int(params["policy"]["params"]["log_std"].shape[-1])


def legacy_agent_part(run_dir: Path, config: Config) -> tuple[dict, dict, dict[str, Any]]:
    """(params [S, ...], norm state dict [S, ...], meta) of a checkpoint without an agent part,
    read by position from its whole state: the networks' leaves (their count and order do not depend
    on the sizes) and the normaliser's, where each driver put them -- the device driver's
    `TrainState` (params first; the actor's normaliser just before the key and two counters), the
    host driver's {"env", "learner"} (the learner's params just before its key, its normaliser
    after the env's arrays; one seed, no seed axis)."""
    leaves, meta = checkpoint.read_leaves(run_dir)
    n = int(meta.get("num_leaves", max(leaves) + 1))
    hp = config.hparams()
    shape_nets = networks_for(config, 1)
    p_abs = jax.eval_shape(lambda: shape_nets.init(jax.random.PRNGKey(0), 1, hp.num_options))
    p_def, n_params = jax.tree.structure(p_abs), len(jax.tree.leaves(p_abs))
    norm_abs = init_norm(1, 1)
    n_norm = len(jax.tree.leaves(norm_abs))

    def take(lo: int, count: int) -> list[np.ndarray]:
        missing = [j for j in range(lo, lo + count) if j not in leaves]
        if lo < 0 or missing:
            raise checkpoint.CheckpointError(f"checkpoint in '{run_dir}' does not hold the agent's "
                                             f"leaves where this version expects them")
        return [leaves[j] for j in range(lo, lo + count)]

    if checkpoint.driver_of(meta) == "host":  # host: {"env": ..., "learner": {sorted keys}}
        from oc_jax.core.learner import init_opt_state  # start-up: legacy host checkpoints only

        n_opt = len(jax.tree.leaves(jax.eval_shape(lambda: init_opt_state(
            jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), p_abs), hp))))
        # learner: norm, obs, opt_state, option, option_steps, params, rng
        start = n - (n_norm + 1 + n_opt + 1 + 1 + n_params + 1)
        params = take(n - 1 - n_params, n_params)
        norm = take(start, n_norm)
        params, norm = ([x[None] for x in params], [x[None] for x in norm])  # one seed
    else:  # device TrainState: params, opt_state, actor (env_state, obs, option, option_steps,
        #    norm), rng, env_steps, iteration
        params = take(0, n_params)
        norm = take(n - 3 - n_norm, n_norm)
    norm_tree = jax.tree.unflatten(jax.tree.structure(norm_abs), norm)
    return (jax.tree.unflatten(p_def, params), serialization.to_state_dict(norm_tree), meta)


def eval_env(agent: SavedAgent) -> Env | None:
    """The device env `agent` is evaluated in: its own, or the config's env on its engine; None for
    host envs (a pool is built per evaluation)."""
    if agent.env is not None or is_host_env(agent.config.env):
        return agent.env
    c = agent.config
    return make_env(c.env, c.episode_length, c.reset_pool, c.physics)


def with_env(agent: SavedAgent, env: str, physics: str = "auto") -> SavedAgent:
    """The same agent acting in another env with the same observation and action sizes (`oc-jax eval
    --env`): e.g. a policy trained on the `quadx_waypoints` twin evaluated in the real
    `pyflyt:QuadX-Waypoints-v4` through the host pool, or the reverse; or in its own env on another
    physics engine (`oc-jax eval --physics`: a C-engine run on MJX)."""
    from oc_jax.envs.host_pool import HostEnvError, HostVecEnv  # start-up: gymnasium, host envs only

    if not ENV_CHECKS["env"](env):
        raise EvalError(f"--env: unknown env '{env}': {env_allowed()}")
    config = check_config(agent.config.replace(env=env, physics=physics))
    new_env = None
    if is_host_env(env):
        try:
            probe = HostVecEnv(env, 1, config.episode_length)
        except HostEnvError as e:
            raise EvalError(f"--env: {e}") from None
        sizes = (probe.observation_size, probe.action_size)
        probe.close()
    else:
        new_env = make_env(env, config.episode_length, config.reset_pool, config.physics)
        sizes = env_sizes(env) or (new_env.observation_size, new_env.action_size)
    have = (agent.agent.observation_size, agent.agent.action_size)
    if tuple(sizes) != have:
        raise EvalError(f"--env: '{env}' has observation/action sizes {tuple(sizes)}, the agent "
                        f"(trained on '{agent.config.env}') {have}")
    return agent._replace(config=config, env=new_env)
