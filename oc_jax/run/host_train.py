"""Host-env runs (gym:, pyflyt:): the compiled program over the env pool, and its checkpoints.

A host run trains through the very program a device run does: `oc_jax.core.train.make_train` with
the pool behind `oc_jax.envs.host_env.HostEnv`, so its rollout is `oc_jax.core.rollout.rollout`
(the pool stepped by an ordered callback) and its update `learner.update`. What is host-side is
only what must be:

* `host_program(config, pool)` -- `init` and `iteration` jitted for one seed (ordered callbacks
  cannot be vmapped; `check_host_config`), cached per static config and pool sizes so runs of one
  static config in a process (tests, resumed runs) trace and compile once; the cached `HostEnv` is
  re-attached to each run's pool;
* `save` / `restore` -- the checkpoint every driver writes (oc_jax/run/checkpoint.py: agent,
  learner, one seed), the pool's replay record (`HostVecEnv.snapshot`) its extras; a restore
  rebuilds the envs by re-seeding and replaying their recorded actions.

Keys are the device path's (`make_train`): init splits k_params, k_env, k_opt, rng (k_env seeds
the pool's reset); each update splits rng, k_roll, k_upd; step t uses split(k_roll, T)[t].
`oc_jax.run.drivers.HostDriver` puts this behind the host loop's driver interface.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from oc_jax.core.config import FIELD_KINDS, Config, ConfigError
from oc_jax.core.train import Trainer, TrainState, make_train
from oc_jax.envs.host_env import HostEnv
from oc_jax.envs.host_pool import HostVecEnv
from oc_jax.run import checkpoint


def check_host_config(config: Config) -> None:
    if config.num_seeds != 1:
        raise ConfigError(f"config field 'num_seeds': must be 1 for host env '{config.env}' (got "
                          f"{config.num_seeds}); run seeds as separate runs (--set seed=N)")
    if config.reset_pool:
        raise ConfigError(f"config field 'reset_pool': must be false for host env '{config.env}' "
                          "(gymnasium envs reset themselves; it applies to device envs only)")


def make_pool(config: Config) -> HostVecEnv:
    """The config's host env pool (`num_envs` envs, `host_vector` mode, `host_step_timeout`)."""
    return HostVecEnv(config.env, config.num_envs, config.episode_length, config.host_vector,
                      step_timeout=config.host_step_timeout or None)


class HostProgram(NamedTuple):
    env: HostEnv  # attached to the current run's pool
    trainer: Trainer
    init: Any  # jitted (key, hp) -> TrainState
    iteration: Any  # jitted (state, hp) -> (state, metrics): one rollout + update
    compiled: dict  # {"iteration": the compiled `iteration`} once `compile_iteration` ran


def compile_iteration(prog: HostProgram, state: TrainState, hp: Any) -> Any:
    """The compiled `iteration` (compiled once per program; calls of `jax.jit` outside it would
    compile again)."""
    if "iteration" not in prog.compiled:
        prog.compiled["iteration"] = prog.iteration.lower(state, hp).compile()
    return prog.compiled["iteration"]


_PROGRAMS: dict[tuple, HostProgram] = {}


def host_program(config: Config, pool: HostVecEnv) -> HostProgram:
    """The jitted program of `config` stepping `pool` (traced and compiled at first call)."""
    check_host_config(config)
    if pool.num_envs != config.num_envs:
        raise ConfigError(f"config field 'num_envs': host env has {pool.num_envs} envs "
                          f"(got {config.num_envs})")
    key = (tuple((k, str(getattr(config, k))) for k, kind in FIELD_KINDS.items() if kind == "static"),
           pool.num_envs, pool.observation_size, pool.action_size, tuple(pool.episode_info_keys))
    if key not in _PROGRAMS:
        env = HostEnv(pool)
        trainer = make_train(config, env=env)
        _PROGRAMS[key] = HostProgram(env, trainer, jax.jit(trainer.init), jax.jit(trainer.iteration),
                                     {})
    prog = _PROGRAMS[key]
    prog.env.attach(pool)
    return prog


def _one_seed(tree: Any) -> Any:
    """A leading seed axis of 1 on every leaf (arrays or abstract shapes): the checkpoint's [S, ...]."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct((1, *x.shape), x.dtype)
                        if isinstance(x, jax.ShapeDtypeStruct) else np.asarray(x)[None], tree)


def save(prog: HostProgram, run_dir: Path, state: TrainState, meta: dict[str, Any]) -> None:
    """Checkpoint update `state.iteration`: the common items (`checkpoint.train_items`, one seed),
    the pool's replay record (`HostVecEnv.snapshot`) the driver's extras, its sizes in meta."""
    pool_arrays, pool_meta = prog.env.pool.snapshot()
    it = int(state.iteration)
    items = checkpoint.train_items(_one_seed(state), {"pool": _one_seed(pool_arrays)})
    checkpoint.save(run_dir, it, items, {**meta, "driver": "host", "step": it,
                                         "env_steps": int(state.env_steps), "pool": pool_meta})


def _legacy_learner(state: TrainState) -> dict[str, Any]:
    """The learner record of a host checkpoint written before the schema (no seed axis)."""
    a = state.actor
    return {"params": state.params, "opt_state": state.opt_state, "rng": state.rng,
            "norm": a.norm, "obs": a.obs, "option": a.option, "option_steps": a.option_steps}


def read(prog: HostProgram, run_dir: Path, config: Config) -> tuple[Any, dict, dict]:
    """The latest host checkpoint of `run_dir` -> (state without its env state (None: the pool's
    replay rebuilds it), the pool's replay record, meta with "step", "env_steps" and the record's
    sizes "pool"); nothing rebuilt. A checkpoint written before the schema is read by the legacy
    reader."""
    meta = checkpoint.read_meta(run_dir)
    checkpoint.check_driver(meta, "host", run_dir)
    abstract = jax.eval_shape(prog.trainer.init, jax.random.PRNGKey(0), config.hparams())
    legacy = checkpoint.is_legacy(meta)
    pool_meta = meta["env"] if legacy else meta["pool"]
    pool_abs = {k: jax.ShapeDtypeStruct(shape, dtype)
                for k, (shape, dtype) in prog.env.pool.snapshot_shapes(pool_meta).items()}
    if legacy:
        tree, meta = checkpoint.restore_legacy(run_dir, {"learner": _legacy_learner(abstract),
                                                         "env": pool_abs})
        lr = tree["learner"]
        state = abstract.replace(
            params=lr["params"], opt_state=lr["opt_state"], rng=lr["rng"],
            actor=abstract.actor.replace(env_state=None, obs=lr["obs"], option=lr["option"],
                                         option_steps=lr["option_steps"], norm=lr["norm"]),
            env_steps=np.int32(meta["env_steps"]), iteration=np.int32(meta["iteration"]))
        return state, tree["env"], {**meta, "step": meta["iteration"], "pool": pool_meta}
    target = _one_seed(abstract)
    items, meta = checkpoint.restore(run_dir, checkpoint.train_items(target,
                                                                     {"pool": _one_seed(pool_abs)}))
    state = checkpoint.train_state(target, items, None)  # the pool's replay rebuilds it
    state, pool_arrays = jax.tree.map(lambda x: np.asarray(x)[0],
                                      (state, items[checkpoint.EXTRAS]["pool"]))
    return state, pool_arrays, meta


def restore(prog: HostProgram, run_dir: Path, config: Config) -> tuple[TrainState, dict[str, Any]]:
    """The latest checkpoint of `run_dir` -> (state, meta); the pool is rebuilt by re-seeding and
    replaying its recorded actions (HostEnvError if that does not reproduce it)."""
    state, pool_arrays, meta = read(prog, run_dir, config)
    raw_obs = prog.env.pool.restore(pool_arrays, meta["pool"])
    env_state = prog.env.initial_state(jax.numpy.asarray(raw_obs))
    return jax.device_put(state.replace(actor=state.actor.replace(env_state=env_state))), meta


def env_versions(name: str) -> dict[str, str]:
    """Package versions behind a host env (recorded in summary.json)."""
    out = {}
    for pkg in ("gymnasium", "pyflyt", "pybullet", "mujoco") if name.startswith("pyflyt:") else (
            "gymnasium", "mujoco"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out
