"""The host-side trainer: a gymnasium vector env (PyFlyt, gymnasium MuJoCo, ...) through the SAME learner.

Only env stepping differs from the on-device path (train.py + rollout.py). Per env step the host calls

* ``act``         -- oc_jax.core.rollout.act, jitted once with the nets bound (a_t, log pi(a_t|s_t));
* the env         -- `HostVecEnv.step` on numpy actions (clipped to [-1, 1], rescaled to the Box);
* ``arrive``      -- oc_jax.core.rollout.arrive, jitted once (normalisers, termination, next option, Q,
  beta); arrive of step t and act of step t+1 run as one jitted call (one dispatch per env step);

fills numpy buffers with the same `Transition` / `StepLog` fields [T, N, ...] as `rollout`, and after
each horizon calls the same `oc_jax.core.learner.update` and `oc_jax.core.train.rollout_metrics`, jitted once.

Key discipline is the device path's, so a host run is reproducible from its seed:
``init``: k_params, k_env, k_opt, rng = split(rng, 4) (k_env seeds the gymnasium envs' reset);
per update: rng, k_roll, k_upd = split(rng, 3); step t uses split(k_roll, T)[t] -> (k_act, k_after).
Fed the same observations, the host and device drivers produce the same transitions and parameters
(tests/test_host.py checks this on a constant-observation probe env).

One seed per run (num_seeds must be 1): seeds of a host env are separate processes/runs.
`oc_jax.run.drivers.HostDriver` puts a `HostTrainer` behind the host loop's driver interface.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.core.config import FIELD_KINDS, Config, ConfigError
from oc_jax.core.learner import init_opt_state, update
from oc_jax.core.losses import option_probs
from oc_jax.core.networks import networks_for
from oc_jax.core.normalize import NormState
from oc_jax.core.rollout import StepLog, Transition, act, arrive, choose_option, first_observation
from oc_jax.core.train import lr_schedule, rollout_metrics


class HostState(NamedTuple):
    """What the host loop carries between updates (params/opt_state/rng as in TrainState)."""

    params: dict
    opt_state: dict
    rng: jax.Array
    obs: np.ndarray  # [N, D] float32 observation to act on (the agent's view: normalised if on)
    norm: NormState  # observation / reward normaliser statistics
    option: np.ndarray  # [N] int32
    option_steps: np.ndarray  # [N] int32
    env_steps: int
    iteration: int


class HostRollout(NamedTuple):
    transitions: Transition  # numpy [T, N, ...]
    log: StepLog  # numpy [T, N]
    crashed: np.ndarray  # bool [T, N]
    episode_info: dict[str, np.ndarray]  # float32 [T, N] (NaN where not done / not reported)


def check_host_config(config: Config) -> None:
    if config.num_seeds != 1:
        raise ConfigError(f"config field 'num_seeds': must be 1 for host env '{config.env}' (got "
                          f"{config.num_seeds}); run seeds as separate runs (--set seed=N)")
    if config.reset_pool:
        raise ConfigError(f"config field 'reset_pool': must be false for host env '{config.env}' "
                          "(gymnasium envs reset themselves; it applies to device envs only)")


# Jitted programs per static config and action size: runs in one process (tests, resumed runs,
# several runs of one static config) trace and compile once. The programs read only static config
# fields (traced ones enter as `hp`), so the static fields are the cache key.
_PROGRAMS: dict[tuple, dict[str, Any]] = {}


def _programs(config: Config, action_size: int) -> dict[str, Any]:
    """The jitted policy step, key splits and update for a static config (shapes traced per obs)."""
    nets = networks_for(config, action_size)
    epochs, mbs, n_opt = config.update_epochs, config.num_minibatches, config.num_options

    def init_fn(rng):
        k_params, k_env, k_opt, rng = jax.random.split(rng, 4)
        return k_params, k_env, k_opt, rng

    def act_fn(params, obs, option, keys, t):
        k_act, k_after = jax.random.split(keys[t])
        action, log_prob = act(nets, params, obs, option, k_act)
        return action, log_prob, k_after

    def after_fn(params, hp, norm, option, final_obs, reset_obs, reward, done, k_after):
        return arrive(nets, params, hp, norm, option, final_obs, reset_obs, reward, done, k_after)

    def after_act_fn(params, hp, norm, option, final_obs, reset_obs, reward, done, k_after, keys,
                     t):
        # arrive of step t-1 fused with act of step t: one dispatch per env step
        norm, arr = arrive(nets, params, hp, norm, option, final_obs, reset_obs, reward, done,
                           k_after)
        return (norm, arr), act_fn(params, arr.obs, arr.next_option, keys, t)

    def first_options(params, raw_obs, hp, k_opt):  # as rollout.init_actor
        norm, obs = first_observation(hp, raw_obs)
        return norm, obs, choose_option(nets, params, obs, nets.q(params, obs), hp.epsilon, k_opt,
                                        nets.active(hp))

    def keys_fn(rng):
        rng, k_roll, k_upd = jax.random.split(rng, 3)
        return rng, jax.random.split(k_roll, config.rollout_length), k_upd

    def update_fn(params, opt_state, tr, log, hp, k_upd, lr_scale):
        probs = option_probs(nets, params, tr.next_obs, tr.next_q, hp.epsilon,
                             nets.active(hp))  # acting params
        params, opt_state, metrics = update(nets, params, opt_state, tr, hp, k_upd, epochs, mbs,
                                            config.advantage, lr_scale, config.diagnostics)
        next_option = tr.option[1:] if config.diagnostics else None  # w_{t+1}, t < T - 1
        return params, opt_state, {**rollout_metrics(tr, log, n_opt, probs, None, next_option,
                                                     nets.active(hp)), **metrics}

    return {"nets": nets, "split_init": jax.jit(init_fn),
            "params_init": jax.jit(nets.init, static_argnums=1), "opt_init": jax.jit(init_opt_state),
            "first_options": jax.jit(first_options), "keys": jax.jit(keys_fn), "act": jax.jit(act_fn),
            "after": jax.jit(after_fn), "after_act": jax.jit(after_act_fn),
            "update": jax.jit(update_fn), "compiled": {}}


class HostTrainer:
    """Builds the host env and the jitted policy step / update for `config` (one seed)."""

    def __init__(self, config: Config, env: Any | None = None):
        check_host_config(config)
        from oc_jax.envs.host import HostVecEnv

        self.config = config
        self.env = env if env is not None else HostVecEnv(
            config.env, config.num_envs, config.episode_length, config.host_vector,
            step_timeout=config.host_step_timeout or None)
        if self.env.num_envs != config.num_envs:
            raise ConfigError(f"config field 'num_envs': host env has {self.env.num_envs} envs "
                              f"(got {config.num_envs})")
        self.hp = config.hparams()
        self.T, self.N = config.rollout_length, config.num_envs
        key = (tuple((k, getattr(config, k)) for k, kind in FIELD_KINDS.items() if kind == "static"),
               self.env.action_size)
        if key not in _PROGRAMS:
            _PROGRAMS[key] = _programs(config, self.env.action_size)
        self._progs = p = _PROGRAMS[key]
        self.nets = p["nets"]
        self._split_init, self._params_init, self._opt_init = p["split_init"], p["params_init"], \
            p["opt_init"]
        self._first_options, self._keys, self._act = p["first_options"], p["keys"], p["act"]
        self._after, self._after_act = p["after"], p["after_act"]
        self.update = p["update"]  # the learner update (+ rollout metrics), compiled once
        self._update_compiled = None
        self.timings = {"acting": 0.0, "update": 0.0}  # seconds, accumulated by `iteration`

    # -- state ---------------------------------------------------------------------------------
    def init(self, rng: jax.Array) -> HostState:
        k_params, k_env, k_opt, rng = self._split_init(rng)
        params = self._params_init(k_params, self.env.observation_size)
        env_seed = int(jax.random.randint(k_env, (), 0, 2**31 - 1))
        raw_obs = self.env.reset(env_seed)
        norm, obs, option = self._first_options(params, raw_obs, self.hp, k_opt)
        obs, option = np.asarray(obs), np.asarray(option)
        opt_state = self._opt_init(params, self.hp)
        self._compile(params, opt_state, norm, raw_obs, obs, option, rng)
        return HostState(params=params, opt_state=opt_state, rng=rng, obs=obs, norm=norm,
                         option=option, option_steps=np.zeros(self.N, np.int32),
                         env_steps=0, iteration=0)

    def _compile(self, params, opt_state, norm, raw_obs, obs, option, rng) -> None:
        """Compile the update and the per-step functions ahead (counted as compile time)."""
        if self._update_compiled is not None:
            return
        if obs.shape[1] in self._progs["compiled"]:
            self._update_compiled = self._progs["compiled"][obs.shape[1]]
            return
        T, N, D, A, O = self.T, self.N, obs.shape[1], self.env.action_size, self.config.num_options
        sd = jax.ShapeDtypeStruct
        f32, i32, b = jnp.float32, jnp.int32, jnp.bool_
        tr = Transition(sd((T, N, D), f32), sd((T, N), i32), sd((T, N, A), f32),
                        sd((T, N), f32), sd((T, N), f32), sd((T, N), b), sd((T, N), b),
                        sd((T, N, D), f32), sd((T, N, O), f32), sd((T, N, O), f32),
                        sd((T, N), b))
        lg = StepLog(sd((T, N), b), sd((T, N), f32), sd((T, N), i32), sd((T, N), b),
                     sd((T, N), i32))
        self._update_compiled = self._progs["compiled"][D] = self.update.lower(
            params, opt_state, tr, lg, self.hp, jax.random.PRNGKey(0),
            lr_schedule(self.config, self.hp, 0)).compile()
        # and the per-step functions (pure: the warm-up results are discarded)
        _, keys, _ = self._keys(rng)
        a, _, k = self._act(params, obs, option, keys, np.int32(0))
        done, rew = np.zeros(self.N, bool), np.zeros(self.N, np.float32)
        jax.block_until_ready(self._after(params, self.hp, norm, option, raw_obs, raw_obs, rew,
                                          done, k))
        jax.block_until_ready(self._after_act(params, self.hp, norm, option, raw_obs, raw_obs,
                                              rew, done, k, keys, np.int32(0)))

    # -- checkpoints -------------------------------------------------------------------------------
    def _learner_abstract(self) -> dict[str, Any]:
        N, D = self.N, self.env.observation_size
        key = jax.eval_shape(lambda: jax.random.PRNGKey(0))
        params = jax.eval_shape(self._params_init, key, D)
        obs = jax.ShapeDtypeStruct((N, D), np.float32)
        norm = jax.eval_shape(self._first_options, params, obs, self.hp, key)[0]
        return {"params": params, "opt_state": jax.eval_shape(self._opt_init, params, self.hp),
                "rng": key, "norm": norm, "obs": obs,
                "option": jax.ShapeDtypeStruct((N,), np.int32),
                "option_steps": jax.ShapeDtypeStruct((N,), np.int32)}

    def save(self, run_dir: Path, state: HostState, meta: dict[str, Any]) -> None:
        """Checkpoint `state.iteration`: learner state, normalisers, keys, counters, and the envs'
        replay record (`HostVecEnv.snapshot`)."""
        from oc_jax.run import checkpoint

        env_arrays, env_meta = self.env.snapshot()
        tree = {"learner": {"params": state.params, "opt_state": state.opt_state, "rng": state.rng,
                            "norm": state.norm, "obs": state.obs, "option": state.option,
                            "option_steps": state.option_steps},
                "env": env_arrays}
        checkpoint.save(run_dir, state.iteration, tree, {
            **meta, "iteration": state.iteration, "env_steps": state.env_steps, "env": env_meta})

    def restore(self, run_dir: Path) -> tuple[HostState, dict[str, Any]]:
        """The latest checkpoint of `run_dir` -> (state, meta); the envs are rebuilt by re-seeding
        and replaying their recorded actions (HostEnvError if that does not reproduce them)."""
        from oc_jax.run import checkpoint

        meta = checkpoint.read_meta(run_dir)
        if "env" not in meta or "iteration" not in meta:
            raise checkpoint.CheckpointError(f"checkpoint in '{run_dir}' is not a host-env checkpoint")
        env_abs = {k: jax.ShapeDtypeStruct(shape, dtype)
                   for k, (shape, dtype) in self.env.snapshot_shapes(meta["env"]).items()}
        tree, meta = checkpoint.restore(run_dir, {"learner": self._learner_abstract(), "env": env_abs})
        raw_obs = self.env.restore(tree["env"], meta["env"])
        lr = tree["learner"]
        dev = jax.device_put({k: lr[k] for k in ("params", "opt_state", "rng", "norm")})
        obs, option = np.asarray(lr["obs"], np.float32), np.asarray(lr["option"], np.int32)
        self._compile(dev["params"], dev["opt_state"], dev["norm"], raw_obs, obs, option, dev["rng"])
        state = HostState(params=dev["params"], opt_state=dev["opt_state"], rng=dev["rng"], obs=obs,
                          norm=dev["norm"], option=option,
                          option_steps=np.asarray(lr["option_steps"], np.int32),
                          env_steps=int(meta["env_steps"]), iteration=int(meta["iteration"]))
        return state, meta

    # -- acting --------------------------------------------------------------------------------
    def rollout(self, state: HostState, step_keys: jax.Array) -> tuple[HostState, HostRollout]:
        """T host steps with fixed params -> numpy Transition / StepLog [T, N] (like `rollout`)."""
        T, N, D, A = self.T, self.N, self.env.observation_size, self.env.action_size
        O = self.config.num_options
        f32 = np.float32
        buf = {"obs": np.empty((T, N, D), f32), "option": np.empty((T, N), np.int32),
               "action": np.empty((T, N, A), f32), "log_prob": np.empty((T, N), f32),
               "reward": np.empty((T, N), f32), "terminated": np.empty((T, N), bool),
               "truncated": np.empty((T, N), bool), "next_obs": np.empty((T, N, D), f32),
               "next_q": np.empty((T, N, O), f32), "next_beta": np.empty((T, N, O), f32),
               "option_terminated": np.empty((T, N), bool)}
        lg = {"done": np.empty((T, N), bool), "episode_return": np.empty((T, N), f32),
              "episode_length": np.empty((T, N), np.int32), "option_ended": np.empty((T, N), bool),
              "option_duration": np.empty((T, N), np.int32)}
        crashed = np.zeros((T, N), bool)
        ep_info = {k: np.full((T, N), np.nan, f32) for k in self.env.episode_info_keys}
        params, hp, norm = state.params, self.hp, state.norm
        obs, option, option_steps = state.obs, state.option, state.option_steps
        action, log_prob, k_after = self._act(params, obs, option, step_keys, np.int32(0))
        for t in range(T):
            action = np.asarray(action)
            s = self.env.step(action)
            done = s.terminated | s.truncated
            reward = np.asarray(s.reward, np.float32)
            if t + 1 < T:  # termination/next option at s_{t+1}, then a_{t+1} ~ pi(.|s_{t+1})
                (norm, arr), (action_n, log_prob_n, k_after_n) = self._after_act(
                    params, hp, norm, option, s.final_obs, s.obs, reward, done, k_after, step_keys,
                    np.int32(t + 1))
            else:
                norm, arr = self._after(params, hp, norm, option, s.final_obs, s.obs, reward, done,
                                        k_after)
            opt_term = np.asarray(arr.option_terminated)
            buf["obs"][t], buf["option"][t], buf["action"][t] = obs, option, action
            buf["log_prob"][t], buf["reward"][t] = np.asarray(log_prob), np.asarray(arr.reward)
            buf["terminated"][t], buf["truncated"][t] = s.terminated, s.truncated
            buf["next_obs"][t], buf["next_q"][t] = np.asarray(arr.next_obs), np.asarray(arr.next_q)
            buf["next_beta"][t], buf["option_terminated"][t] = np.asarray(arr.next_beta), opt_term
            ended = opt_term | done
            next_option = arr.next_option
            steps = option_steps + 1
            lg["done"][t], lg["episode_return"][t] = done, s.episode_return
            lg["episode_length"][t], lg["option_ended"][t] = s.episode_length, ended
            lg["option_duration"][t] = steps
            crashed[t] = s.crashed
            for k in ep_info:
                ep_info[k][t] = s.episode_info[k]
            obs, option = np.asarray(arr.obs), np.asarray(next_option)
            if t + 1 < T:
                action, log_prob, k_after = action_n, log_prob_n, k_after_n
            option_steps = np.where(ended, 0, steps).astype(np.int32)
        state = state._replace(obs=obs, option=option, option_steps=option_steps, norm=norm)
        return state, HostRollout(Transition(**buf), StepLog(**lg), crashed, ep_info)

    # -- one update ----------------------------------------------------------------------------
    def iteration(self, state: HostState) -> tuple[HostState, dict[str, Any], HostRollout]:
        """Rollout one horizon on the host, then the shared update. -> (state, metrics, rollout)."""
        t0 = time.perf_counter()
        rng, step_keys, k_upd = self._keys(state.rng)
        state, ro = self.rollout(state, step_keys)
        t1 = time.perf_counter()
        upd = self._update_compiled if self._update_compiled is not None else self.update
        params, opt_state, metrics = upd(state.params, state.opt_state, ro.transitions, ro.log,
                                         self.hp, k_upd,
                                         lr_schedule(self.config, self.hp, state.iteration))
        metrics = jax.device_get(metrics)
        self.timings["acting"] += t1 - t0
        self.timings["update"] += time.perf_counter() - t1
        env_steps = state.env_steps + self.config.horizon
        state = state._replace(params=params, opt_state=opt_state, rng=rng, env_steps=env_steps,
                               iteration=state.iteration + 1)
        metrics = {k: np.asarray(v) for k, v in metrics.items()}
        metrics.update(host_metrics(ro, self.env.restarts))
        metrics["env_steps"] = np.asarray(env_steps)
        return state, metrics, ro

    def close(self) -> None:
        self.env.close()


def host_metrics(ro: HostRollout, restarts: int) -> dict[str, np.ndarray]:
    """Host-only scalars: finished-episode means of the env's episode info (e.g. PyFlyt's
    `num_targets_reached` as `episode_num_targets_reached`), crashed episodes, restarts so far."""
    done = ro.log.done
    out = {}
    for k, v in ro.episode_info.items():
        vals = v[done & np.isfinite(v)]
        out[f"episode_{k}"] = np.asarray(vals.mean() if vals.size else np.nan, np.float32)
    out["crashed_episodes"] = np.asarray(int(ro.crashed.sum()))
    out["worker_restarts"] = np.asarray(int(restarts))
    return out


def env_versions(name: str) -> dict[str, str]:
    """Package versions behind a host env (recorded in summary.json)."""
    from importlib import metadata

    out = {}
    for pkg in ("gymnasium", "pyflyt", "pybullet", "mujoco") if name.startswith("pyflyt:") else (
            "gymnasium", "mujoco"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


