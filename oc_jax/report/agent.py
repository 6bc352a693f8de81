"""A saved agent: one seed's trained parameters and normaliser statistics, read from a run folder.

`load_agent(run_dir)` restores the parameters of one seed from the run's last orbax checkpoint
(oc_jax/run/checkpoint.py; host runs: oc_jax/run/host_train.py's checkpoint, nothing replayed)
and its `config.yaml`. `with_env` points the agent at another env with the same observation and
action sizes (`oc-jax eval --env`). `EvalError` is the one-line error of everything evaluation
refuses (no config, no checkpoint, unknown agent seed, other sizes, ...).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from oc_jax.core.config import Config
from oc_jax.core.config import load as load_config
from oc_jax.core.networks import OptionCriticNets
from oc_jax.core.normalize import NormState
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.base import Env
from oc_jax.envs.registry import HOST_PREFIXES, is_host_env, known_envs, make_env
from oc_jax.run import checkpoint


class EvalError(ValueError):
    """The run folder cannot be evaluated (no config, no checkpoint, unknown agent seed, ...)."""


class Agent(NamedTuple):
    config: Config
    env: Env | None  # the on-device env; None for host envs (a pool is built per evaluation)
    nets: OptionCriticNets
    params: dict  # one seed's parameters (no seed axis)
    norm: NormState  # its observation / reward normaliser statistics at the checkpoint
    seed: int  # the training seed this agent belongs to
    checkpoint: dict  # the checkpoint's meta (chunk, env_steps, ...)


def key_name(k: Any) -> str:
    """A pytree path entry's name (dict key or sequence index) as a string."""
    return str(getattr(k, "key", getattr(k, "idx", k)))


def load_agent(run_dir: str | Path, agent_seed: int | None = None) -> Agent:
    """Config and parameters of one trained seed (default: the run's first) from RUN_DIR."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise EvalError(f"'{run_dir}' is not a run folder (no config.yaml)")
    config = load_config(run_dir / "config.yaml")
    if is_host_env(config.env):
        return load_host_agent(run_dir, config)
    seeds = list(range(config.seed, config.seed + config.num_seeds))
    if agent_seed is None:
        agent_seed = seeds[0]
    if agent_seed not in seeds:
        raise EvalError(f"--agent {agent_seed}: the run trained seeds {seeds[0]}..{seeds[-1]}")
    trainer = make_train(config)
    init = jax.vmap(trainer.init, in_axes=(0, None))
    abstract = jax.eval_shape(init, seed_keys(config.seed, config.num_seeds), config.hparams())
    state, meta = checkpoint.restore(run_dir, abstract)
    i = seeds.index(agent_seed)
    params = jax.tree.map(lambda x: jnp.asarray(x[i]), state.params)
    norm = jax.tree.map(lambda x: jnp.asarray(x[i]), state.actor.norm)
    return Agent(config, trainer.env, trainer.nets, params, norm, agent_seed, meta)


def load_host_agent(run_dir: Path, config: Config) -> Agent:
    """A host run's agent from its checkpoint (`host_train.read`: the learner state only; the
    pool is built for the shapes and closed, its envs are not replayed)."""
    from oc_jax.run import host_train  # start-up: gymnasium, host agents only

    pool = host_train.make_pool(config)
    try:
        prog = host_train.host_program(config, pool)
        learner, _, meta = host_train.read(prog, run_dir, config)
    finally:
        pool.close()
    return Agent(config, None, prog.trainer.nets, learner["params"], learner["norm"], config.seed,
                 meta)


def with_env(agent: Agent, env: str, physics: str = "auto") -> Agent:
    """The same agent acting in another env with the same observation and action sizes (`oc-jax eval
    --env`): e.g. a policy trained on the `quadx_waypoints` twin evaluated in the real
    `pyflyt:QuadX-Waypoints-v4` through the host pool, or the reverse; or in its own env on another
    physics engine (`oc-jax eval --physics`: a C-engine run on MJX)."""
    from oc_jax.envs.host import HostEnvError, HostVecEnv  # start-up: gymnasium, host envs only

    if not (env in known_envs() or is_host_env(env)):
        raise EvalError(f"--env: unknown env '{env}': one of {', '.join(known_envs())}, or "
                        f"{' / '.join(p + '<id>' for p in HOST_PREFIXES)}")
    config = agent.config.replace(env=env, physics=physics)
    if is_host_env(env):
        try:
            probe = HostVecEnv(env, 1, config.episode_length)
        except HostEnvError as e:
            raise EvalError(f"--env: {e}") from None
        sizes, new_env = (probe.observation_size, probe.action_size), None
        probe.close()
    else:
        new_env = make_env(env, config.episode_length, config.reset_pool, config.physics)
        sizes = (new_env.observation_size, new_env.action_size)
    obs_size = int(agent.norm.obs.mean.shape[-1])
    act_size = int(nets_action_size(agent))
    if sizes != (obs_size, act_size):
        raise EvalError(f"--env: '{env}' has observation/action sizes {sizes}, the agent "
                        f"(trained on '{agent.config.env}') {(obs_size, act_size)}")
    return agent._replace(config=config, env=new_env)


def nets_action_size(agent: Agent) -> int:
    """The action size of an agent's networks (read from its parameters' log-std leaves)."""
    sizes = {int(x.shape[-1]) for path, x in jax.tree_util.tree_leaves_with_path(agent.params)
             if "log_std" in key_name(path[-1])}
    return sizes.pop() if len(sizes) == 1 else (agent.env.action_size if agent.env else -1)
