"""Evaluation of a saved agent: episode returns and per-step option traces, written to the run folder.

`load_agent(run_dir)` restores the trained parameters of one seed from the run's last orbax
checkpoint (oc_jax/run/checkpoint.py) and its `config.yaml`. `make_evaluate` builds a jittable program
that plays `episodes` episodes in parallel (one per env, `episode_length` steps, so every env finishes
exactly one episode; steps after an env's episode ended are masked out). Each step is
`oc_jax.core.rollout.rollout(..., length=1)` -- the training rollout's own step, i.e. the shared `act` /
`after_step` -- so evaluation cannot drift from training; between steps the program records the
physics state s_t (MJX envs: qpos, qvel) for the trace, the plots and the video.

The agent acts on observations normalised with its saved statistics (when `normalize_obs` is on),
as at the end of training. `--deterministic` is the same step with the Gaussian's sigma set to 0
(the mean action) and the greedy option whenever one is chosen (epsilon = 0; the learned softmax
policy over options at temperature ~0). Terminations are still sampled from beta: they are what is
being inspected, and thresholding beta would change when options end. Either way the run is
reproducible: same run folder, agent and `--seed` give the same returns and traces.

`write_eval` writes, into `RUN_DIR/eval/` (refused if it exists and is not empty, unless overwrite):

* ``returns.csv``  -- episode, return, length;
* ``trace.csv``    -- episode, step, option, beta (beta_{w_t}(s_{t+1})), option_terminated, reward,
                      done, and for MJX envs a few state quantities of s_t (`STATE_QUANTITIES`);
* ``physics.npz``  -- MJX envs: qpos [T, E, nq], qvel [T, E, nv], body world heights body_z
                      [T, E, nbody] of s_t and the valid mask [T, E]; PyFlyt: position, targets;
* ``eval.json``    -- what was evaluated (agent seed, checkpoint, seed, mode) and the return and
                      option statistics (oc_jax/core/analysis.py) over the evaluation.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.core.analysis import option_stats
from oc_jax.core.config import Config, ConfigError, HParams
from oc_jax.core.config import load as load_config
from oc_jax.core.losses import option_probs, take
from oc_jax.core.networks import OptionCriticNets
from oc_jax.core.normalize import NormState, normalize_obs
from oc_jax.core.rollout import ActorState, choose_option, rollout
from oc_jax.envs.base import Env
from oc_jax.run.folders import EVAL_DIR, check_replaceable, staged_folder

# Named state quantities of s_t written to trace.csv per MJX env: name -> (field, index).
STATE_QUANTITIES: dict[str, dict[str, tuple[str, int]]] = {
    "inverted_pendulum": {"cart_position": ("qpos", 0), "pole_angle": ("qpos", 1)},
    # walker2d: torso_height is the torso body's world z (brax's healthy range is 0.8-2.0 m);
    # qpos[1] (rootz) is relative to its 1.25 m start
    "walker2d": {"torso_x": ("qpos", 0), "torso_height": ("body_z", 1), "torso_angle": ("qpos", 2),
                 "forward_velocity": ("qvel", 0)},
    "pyflyt:": {"x": ("position", 0), "y": ("position", 1), "z": ("position", 2)},  # any PyFlyt env
}


class EvalError(ValueError):
    """The run folder cannot be evaluated (no config, no checkpoint, unknown agent seed, ...)."""


class Agent(NamedTuple):
    config: Config
    env: Env | None  # the on-device env; None for host envs (stepped by `evaluate_host`)
    nets: OptionCriticNets
    params: dict  # one seed's parameters (no seed axis)
    norm: NormState  # its observation / reward normaliser statistics at the checkpoint
    seed: int  # the training seed this agent belongs to
    checkpoint: dict  # the checkpoint's meta (chunk, env_steps, ...)


class EvalTrace(NamedTuple):
    """numpy arrays [T, E] (T = episode_length steps of E episodes), time first."""

    option: np.ndarray  # int w_t
    beta: np.ndarray  # beta_{w_t}(s_{t+1})
    next_beta: np.ndarray  # [T, E, O]
    option_probs: np.ndarray  # [T, E, O] pi_Omega(.|s_{t+1}) of the acting policy
    option_terminated: np.ndarray  # bool
    option_ended: np.ndarray  # bool
    option_duration: np.ndarray  # int
    reward: np.ndarray  # raw env reward r_t (not the normalised one the learner sees)
    done: np.ndarray  # bool: the episode ended at s_{t+1}
    valid: np.ndarray  # bool: step t belongs to the env's first episode
    episode_return: np.ndarray  # [E]
    episode_length: np.ndarray  # [E]
    physics: dict[str, np.ndarray]  # MJX: qpos [T, E, nq], qvel [T, E, nv] of s_t; else empty


def load_agent(run_dir: str | Path, agent_seed: int | None = None) -> Agent:
    """Config and parameters of one trained seed (default: the run's first) from RUN_DIR."""
    from oc_jax.core.train import make_train, seed_keys
    from oc_jax.envs.registry import is_host_env
    from oc_jax.run import checkpoint

    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise EvalError(f"'{run_dir}' is not a run folder (no config.yaml)")
    config = load_config(run_dir / "config.yaml")
    if is_host_env(config.env):
        return _load_host_agent(run_dir, config)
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


def _scale_leaves(params: dict, match, value) -> tuple[dict, int]:
    n = [0]

    def f(path, x):
        if match(path):
            n[0] += 1
            return value(x)
        return x

    return jax.tree_util.tree_map_with_path(f, params), n[0]


def _key(k) -> str:
    return str(getattr(k, "key", getattr(k, "idx", k)))


def _load_host_agent(run_dir: Path, config: Config) -> Agent:
    """A host run's agent from its checkpoint (`HostTrainer.restore`, where host checkpoints exist)."""
    from oc_jax.run.host_train import HostTrainer

    if not hasattr(HostTrainer, "restore"):
        raise EvalError(f"run '{run_dir}' trained host env '{config.env}': host runs write no "
                        "checkpoint yet, so there is no saved agent to evaluate")
    trainer = HostTrainer(config)
    try:
        state, meta = trainer.restore(run_dir)
    finally:
        trainer.close()
    return Agent(config, None, trainer.nets, state.params, state.norm, config.seed, meta)


def with_env(agent: Agent, env: str) -> Agent:
    """The same agent acting in another env with the same observation and action sizes (`oc-jax eval
    --env`): e.g. a policy trained on the `quadx_waypoints` twin evaluated in the real
    `pyflyt:QuadX-Waypoints-v4` through the host adapter, or the reverse."""
    from oc_jax.envs.host import HostEnvError, HostVecEnv
    from oc_jax.envs.registry import HOST_PREFIXES, is_host_env, known_envs, make_env

    if not (env in known_envs() or is_host_env(env)):
        raise EvalError(f"--env: unknown env '{env}': one of {', '.join(known_envs())}, or "
                        f"{' / '.join(p + '<id>' for p in HOST_PREFIXES)}")
    config = agent.config.replace(env=env, physics="auto")  # the target's default engine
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
             if "log_std" in _key(path[-1])}
    return sizes.pop() if len(sizes) == 1 else (agent.env.action_size if agent.env else -1)


def with_zero_std(params: dict) -> dict:
    """The same parameters with every policy log-std at -inf: `act` then returns the mean action
    exactly (sigma = 0; its log-prob is NaN and unused)."""
    out, n = _scale_leaves(params, lambda path: any(_key(k) == "log_std" for k in path),
                           lambda x: jnp.full_like(x, -jnp.inf))
    if n == 0:
        raise EvalError("deterministic evaluation: the policy parameters have no 'log_std'")
    return out


GREEDY_LOGIT_SCALE = 1e6


def with_greedy_selector(params: dict) -> dict:
    """The learned softmax policy over options at temperature ~0: the selector's output layer
    (kernel and bias) times 1e6, so its logits are scaled by 1e6 and `choose_option`'s categorical
    sample is the argmax (up to logit gaps below ~1e-5). No-op without a selector."""
    if "selector" not in params:
        return params
    sel = params["selector"]
    mlp = dict(sel["params"]["logits"])  # the selector MLP: Dense_0 .. Dense_<len(hidden_sizes)>
    last = max(mlp, key=lambda n: int(n.split("_")[-1]))
    mlp[last] = jax.tree.map(lambda x: x * GREEDY_LOGIT_SCALE, mlp[last])
    return {**params, "selector": {**sel, "params": {**sel["params"], "logits": mlp}}}


def deterministic_params(params: dict) -> dict:
    """Mean action and greedy option choice (see `with_zero_std`, `with_greedy_selector`)."""
    return with_greedy_selector(with_zero_std(params))


def _physics(inner: Any) -> dict[str, jax.Array]:
    ps = getattr(inner, "pipeline_state", None)  # brax State on MJX: mjx.Data
    if ps is None:
        return {}
    return {"qpos": ps.qpos, "qvel": ps.qvel, "body_z": ps.xpos[..., 2]}  # body_z: world heights


def make_evaluate(env: Env, nets: OptionCriticNets, episodes: int, max_steps: int):
    """-> eval(params, norm, hp, rng): (Transition [T, E], StepLog [T, E], physics {k: [T, E, .]}).

    The actor starts from the agent's saved normaliser statistics (`norm`: the checkpoint's; the
    per-env discounted returns restart at 0), so observations are normalised as at the end of
    training; the statistics stay frozen during the evaluation (`learn_stats=False`).
    """
    def run(params: dict, norm: NormState, hp: HParams, rng: jax.Array):
        k_reset, k_opt, k_run = jax.random.split(rng, 3)
        env_state = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))
        norm = norm.replace(discounted_return=jnp.zeros((episodes,), jnp.float32))
        obs = normalize_obs(norm, env_state.obs, hp)
        option = choose_option(nets, params, obs, nets.q(params, obs), hp.epsilon, k_opt,
                               nets.active(hp))  # line 4
        actor = ActorState(env_state, obs, option, jnp.zeros_like(option), norm)

        def step(actor, key):
            phys = _physics(actor.env_state.inner)  # s_t
            actor, tr, log = rollout(env, nets, params, hp, actor, key, 1, learn_stats=False)
            return actor, (jax.tree.map(lambda x: x[0], (tr, log)), phys)

        _, ((tr, log), phys) = jax.lax.scan(step, actor, jax.random.split(k_run, max_steps))
        return tr, log, phys

    return run


_EVAL_CACHE: dict = {}


def _compiled_eval(agent: Agent, episodes: int):
    """The jitted eval program, cached per (static config, episodes): repeated evaluations of runs
    with the same shapes (e.g. several seeds or eval seeds) compile once per process."""
    from oc_jax.core.config import FIELD_KINDS, to_dict

    static = tuple((k, str(v)) for k, v in to_dict(agent.config).items() if FIELD_KINDS[k] == "static")
    key = (static, episodes)
    if key not in _EVAL_CACHE:
        _EVAL_CACHE[key] = jax.jit(make_evaluate(agent.env, agent.nets, episodes,
                                                 agent.config.episode_length))
    return _EVAL_CACHE[key]


def evaluate(agent: Agent, episodes: int = 10, deterministic: bool = False,
             seed: int = 0) -> EvalTrace:
    """Play `episodes` episodes with `agent` (in parallel, one per env) -> numpy EvalTrace."""
    if not (isinstance(episodes, int) and episodes >= 1):
        raise EvalError(f"--episodes: must be an integer >= 1 (got {episodes!r})")
    cfg = agent.config
    params = deterministic_params(agent.params) if deterministic else agent.params
    hp = cfg.hparams()
    if deterministic:
        hp = hp.replace(epsilon=jnp.float32(0.0))
    run = _compiled_eval(agent, episodes)
    tr, log, phys = run(params, agent.norm, hp, jax.random.PRNGKey(seed))
    probs = option_probs(agent.nets, params, tr.next_obs, tr.next_q, hp.epsilon, agent.nets.active(hp))
    tr, log, phys, probs = jax.device_get((tr, log, phys, probs))
    done = np.asarray(log.done)
    valid = (np.cumsum(done, axis=0) - done) == 0  # up to and including the first episode end
    first_end = np.argmax(done, axis=0)  # every env ends by episode_length (TimeLimit)
    cols = np.arange(episodes)
    ret = np.asarray(log.episode_return)  # raw return so far, including step t
    reward = np.diff(np.concatenate([np.zeros((1, episodes), ret.dtype), ret]), axis=0)
    return EvalTrace(
        option=np.asarray(tr.option), beta=np.asarray(take(jnp.asarray(tr.next_beta), tr.option)),
        next_beta=np.asarray(tr.next_beta), option_probs=np.asarray(probs),
        option_terminated=np.asarray(tr.option_terminated), option_ended=np.asarray(log.option_ended),
        option_duration=np.asarray(log.option_duration), reward=np.where(valid, reward, 0.0),
        done=done, valid=valid, episode_return=ret[first_end, cols],
        episode_length=np.asarray(log.episode_length)[first_end, cols],
        physics={k: np.asarray(v) for k, v in phys.items()})


def _pyflyt_probe(vec: Any) -> Any:
    """The unwrapped PyFlyt env behind a 1-env HostVecEnv (None if not reachable or not PyFlyt)."""
    try:
        u = vec._vec.envs[0].unwrapped
    except (AttributeError, IndexError):
        return None
    return u if hasattr(u, "waypoints") and hasattr(getattr(u, "env", None), "state") else None


_HOST_FNS: dict = {}


def _host_step_fns(nets: OptionCriticNets):
    """The jitted shared step functions for host evaluation, cached per networks (flax modules are
    hashable dataclasses), so repeated evaluations compile once."""
    from oc_jax.core.rollout import act, arrive

    if nets not in _HOST_FNS:
        _HOST_FNS[nets] = (
            jax.jit(lambda p, o, w, k: act(nets, p, o, w, k)),
            jax.jit(lambda p, h, n, w, f, r, rew, d, k: arrive(nets, p, h, n, w, f, r, rew, d, k,
                                                               learn_stats=False)),
            jax.jit(lambda p, n, raw, h, k: (lambda o: (o, choose_option(
                nets, p, o, nets.q(p, o), h.epsilon, k, nets.active(h))))(normalize_obs(n, raw, h))),
            jax.jit(lambda p, o, q, h: option_probs(nets, p, o, q, h.epsilon, nets.active(h))))
    return _HOST_FNS[nets]


def evaluate_host(agent: Agent, episodes: int = 10, deterministic: bool = False, seed: int = 0,
                  env: Any | None = None) -> EvalTrace:
    """Host envs (PyFlyt, gym:): `episodes` episodes one after another on one env, through the same
    jitted `act` / `arrive` as the host trainer. PyFlyt: physics holds the drone position of s_t
    [T, E, 3] and each episode's waypoints `targets` [E, K, 3]."""
    from oc_jax.envs.host import HostVecEnv

    if not (isinstance(episodes, int) and episodes >= 1):
        raise EvalError(f"--episodes: must be an integer >= 1 (got {episodes!r})")
    cfg, nets = agent.config, agent.nets
    params = deterministic_params(agent.params) if deterministic else agent.params
    hp = cfg.hparams()
    if deterministic:
        hp = hp.replace(epsilon=jnp.float32(0.0))
    own = env is None
    vec = HostVecEnv(cfg.env, 1, cfg.episode_length) if own else env
    act_j, arrive_j, first_j, probs_j = _host_step_fns(nets)
    rng = jax.random.PRNGKey(seed)
    norm = agent.norm.replace(discounted_return=jnp.zeros((1,), jnp.float32))
    try:
        raw = vec.reset(seed)
        fly = _pyflyt_probe(vec)  # after reset: PyFlyt builds its simulator there
        rng, k = jax.random.split(rng)
        obs, option = first_j(params, norm, raw, hp, k)
        episodes_rec, targets = [], []
        steps = 0
        for _ in range(episodes):
            rec: dict[str, list] = {k: [] for k in ("option", "next_beta", "next_q", "next_obs",
                                                    "option_terminated", "reward", "done",
                                                    "duration", "position")}
            if fly is not None:
                targets.append(np.array(fly.waypoints.targets, np.float32).reshape(-1, 3))
            ret, length = 0.0, 0
            for _t in range(cfg.episode_length):
                if fly is not None:
                    rec["position"].append(np.array(fly.env.state(0)[-1], np.float32))
                rng, k_act, k_after = jax.random.split(rng, 3)
                action, _ = act_j(params, obs, option, k_act)
                s = vec.step(np.asarray(action))
                done = s.terminated | s.truncated
                norm, arr = arrive_j(params, hp, norm, option, s.final_obs, s.obs, s.reward, done,
                                     k_after)
                term = bool(np.asarray(arr.option_terminated)[0])
                steps = steps + 1
                rec["option"].append(int(np.asarray(option)[0]))
                rec["next_beta"].append(np.asarray(arr.next_beta)[0])
                rec["next_q"].append(np.asarray(arr.next_q)[0])
                rec["next_obs"].append(np.asarray(arr.next_obs)[0])
                rec["option_terminated"].append(term)
                rec["reward"].append(float(s.reward[0]))
                rec["done"].append(bool(done[0]))
                rec["duration"].append(steps)
                ret, length = float(s.episode_return[0]), int(s.episode_length[0])
                if term or done[0]:
                    steps = 0
                obs, option = arr.obs, arr.next_option
                if done[0]:
                    break
            episodes_rec.append((rec, ret, length))
    finally:
        if own:
            vec.close()
    T, E = max(len(r["option"]) for r, _, _ in episodes_rec), episodes
    O = cfg.num_options

    def pad(key, shape=(), dtype=np.float32):
        out = np.zeros((T, E) + shape, dtype)
        for e, (r, _, _) in enumerate(episodes_rec):
            if r[key]:
                out[:len(r[key]), e] = np.asarray(r[key], dtype).reshape((-1,) + shape)
        return out

    valid = np.zeros((T, E), bool)
    for e, (r, _, _) in enumerate(episodes_rec):
        valid[:len(r["option"]), e] = True
    option, next_beta, done = pad("option", (), np.int32), pad("next_beta", (O,)), pad("done", (), bool)
    term = pad("option_terminated", (), bool)
    probs = np.asarray(probs_j(params, jnp.asarray(pad("next_obs", (vec.observation_size,))),
                               jnp.asarray(pad("next_q", (O,))), hp))
    physics = {}
    if fly is not None:
        physics["position"] = pad("position", (3,))
        k_max = max(len(t) for t in targets)
        physics["targets"] = np.full((E, k_max, 3), np.nan, np.float32)
        for e, t in enumerate(targets):
            physics["targets"][e, :len(t)] = t
    return EvalTrace(
        option=option, beta=np.take_along_axis(next_beta, option[..., None], -1)[..., 0],
        next_beta=next_beta, option_probs=probs, option_terminated=term,
        option_ended=(term | done) & valid, option_duration=pad("duration", (), np.int32),
        reward=pad("reward"), done=done, valid=valid,
        episode_return=np.array([r for _, r, _ in episodes_rec], np.float32),
        episode_length=np.array([n for _, _, n in episodes_rec], np.int32), physics=physics)


def trace_stats(trace: EvalTrace) -> dict[str, Any]:
    """The option statistics of oc_jax/core/analysis.py over the evaluation's valid steps."""
    s = option_stats(trace.option, trace.option_ended, trace.option_duration,
                     trace.option_terminated, trace.done, trace.next_beta, trace.option_probs,
                     trace.next_beta.shape[-1], valid=trace.valid)
    return {k: _json(np.asarray(v)) for k, v in s.items()}


def _json(x: np.ndarray) -> Any:
    if x.ndim == 0:
        v = x.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return [_json(v) for v in x]


def state_columns(env_name: str, trace: EvalTrace) -> dict[str, np.ndarray]:
    """The named state quantities of s_t for trace.csv ({} for non-MJX envs)."""
    if not trace.physics:
        return {}
    table = STATE_QUANTITIES.get(env_name) or STATE_QUANTITIES.get(env_name.split(":")[0] + ":", {})
    return {name: trace.physics[field][..., i] for name, (field, i) in table.items()
            if field in trace.physics}


def write_eval(agent: Agent, trace: EvalTrace, out: Path, info: dict[str, Any]) -> dict[str, Any]:
    """Write returns.csv, trace.csv, physics.npz (MJX) and eval.json into `out` (already prepared)."""
    with open(out / "returns.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "return", "length"])
        for e, (r, n) in enumerate(zip(trace.episode_return, trace.episode_length)):
            w.writerow([e, f"{float(r):.6g}", int(n)])
    extra = state_columns(agent.config.env, trace)
    with open(out / "trace.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "step", "option", "beta", "option_terminated", "reward", "done",
                    *extra])
        for e in range(trace.option.shape[1]):
            for t in np.flatnonzero(trace.valid[:, e]):
                w.writerow([e, int(t), int(trace.option[t, e]), f"{float(trace.beta[t, e]):.6g}",
                            int(trace.option_terminated[t, e]), f"{float(trace.reward[t, e]):.6g}",
                            int(trace.done[t, e]), *(f"{float(v[t, e]):.6g}" for v in extra.values())])
    if trace.physics:
        np.savez_compressed(out / "physics.npz", valid=trace.valid, **trace.physics)
    returns = trace.episode_return.astype(float)
    summary = {
        **info, "env": agent.config.env, "num_options": agent.config.num_options,
        "agent_seed": agent.seed, "checkpoint_env_steps": agent.checkpoint.get("env_steps"),
        "episodes": int(returns.size), "return_mean": float(returns.mean()),
        "return_std": float(returns.std()), "returns": [float(r) for r in returns],
        "lengths": [int(n) for n in trace.episode_length], "option_stats": trace_stats(trace),
    }
    (out / "eval.json").write_text(json.dumps(summary, indent=2))
    return summary


def run_eval(run_dir: str | Path, episodes: int = 10, deterministic: bool = False, seed: int = 0,
             agent_seed: int | None = None, out: str | Path | None = None,
             overwrite: bool = False, env: str | None = None) -> dict[str, Any]:
    """`oc-jax eval`: load, evaluate, write (into RUN_DIR/eval unless `out`); -> eval.json's dict.
    `env`: evaluate in this env instead of the trained one (`with_env`)."""
    if not (isinstance(episodes, int) and episodes >= 1):
        raise EvalError(f"--episodes: must be an integer >= 1 (got {episodes!r})")
    out_dir = Path(out) if out is not None else Path(run_dir) / EVAL_DIR
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):  # before the slow part
        if not overwrite:
            raise EvalError(f"evaluation folder '{out_dir}' already exists and is not empty: pass "
                            "--out for another one or --overwrite")
        check_replaceable(out_dir, ("eval",), "evaluation folder", error=EvalError)
    try:
        agent = load_agent(run_dir, agent_seed)
    except ConfigError as e:
        raise EvalError(f"run '{run_dir}': {e}") from None
    trained_env = agent.config.env
    if env is not None and env != trained_env:
        agent = with_env(agent, env)
    trace = (evaluate_host if agent.env is None else evaluate)(agent, episodes, deterministic, seed)
    # written into a marked temporary sibling, then swapped in whole (folders.staged_folder)
    with staged_folder(out_dir, "eval", overwrite, "evaluation folder", EvalError) as tmp:
        summary = write_eval(agent, trace, tmp, {"run_dir": str(run_dir), "seed": seed,
                                                 "deterministic": deterministic,
                                                 "trained_env": trained_env})
    summary["out_dir"] = str(out_dir)
    return summary


def read_trace(eval_dir: str | Path) -> dict[str, np.ndarray]:
    """trace.csv -> {column: array [rows]} (for plots)."""
    with open(Path(eval_dir) / "trace.csv") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    out = {k: body[:, i] for i, k in enumerate(header)}
    for k in ("episode", "step", "option", "option_terminated", "done"):
        out[k] = out[k].astype(int)
    return out
