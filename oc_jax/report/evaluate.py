"""Evaluation of a saved agent through the training rollout: episode returns and option traces.

Every env plays through `oc_jax.core.rollout.rollout` -- the training rollout's own step (the
policy of `oc_jax.core.agent.make_policy`, `arrive`, `selection.after_step`) from the one actor init
(`agent.start`), so evaluation cannot drift from training:

* device envs (`evaluate`): `make_evaluate` builds one jittable program that plays `episodes`
  episodes in parallel (one per env, `episode_length` steps, so every env finishes exactly one
  episode; steps after an env's episode ended are masked out). Each step is
  `rollout(..., length=1)`; between steps the program records the env's `physics` of s_t (MuJoCo
  envs on either engine: qpos, qvel; the QuadX twin: the drone position and the waypoints) for the
  trace, the plots and the video.
* host envs (`evaluate_host`; gym:, pyflyt:): one env of the host pool (oc_jax/envs/host_env.py)
  plays the episodes one after another. The compiled program runs `HOST_CHUNK` steps of the same
  per-step rollout at a time until `episodes` episodes ended; the pool's `probe` records the same
  of s_t (gymnasium's MuJoCo envs: qpos, qvel; PyFlyt: the drone position and each episode's
  waypoints).

Fields the env's render spec lists as `per_episode` (waypoints) are kept once per episode, as it
started.

The agent acts on observations normalised with its saved statistics (when `normalize_obs` is on),
as at the end of training. `--deterministic` is the same step with the Gaussian's sigma set to 0
(the mean action) and the greedy option whenever one is chosen (the argmax of Q_Omega, or of the
learned policy over options): a flag of the policy (`agent.make_policy`), the parameters are the
agent's own. Terminations are still sampled
from beta: they are what is being inspected, and thresholding beta would change when options end.
Either way the run is reproducible: same run folder, agent and `--seed` give the same returns and
traces. `run_eval` is `oc-jax eval`: load (agent.py), evaluate, write (eval_files.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.core.agent import ActorState, Policy, make_policy, start
from oc_jax.core.config import FIELD_KINDS, Config, ConfigError, HParams, to_dict
from oc_jax.core.networks import OptionCriticNets
from oc_jax.core.normalize import NormState
from oc_jax.core.rollout import rollout
from oc_jax.core.selection import take
from oc_jax.envs.base import Env
from oc_jax.envs.registry import is_host_env, render_spec, resolve_physics
from oc_jax.report.agent import EvalError, SavedAgent, eval_env, load_agent, with_env
from oc_jax.report.eval_files import EvalTrace, write_eval
from oc_jax.run.folders import EVAL_DIR, staged_folder
from oc_jax.run.preflight import check_count, check_new_dir

HOST_CHUNK = 100  # host evaluation: env steps per compiled call
MAX_EPISODES = 10_000  # a device evaluation plays its episodes in parallel, one batch
DEFAULT_EPISODES = 10  # what `oc-jax eval` plays, and plot-options / render when they evaluate first
OUT_HINT = "pass --out for another one or --overwrite"


def eval_start(env: Env, nets: OptionCriticNets, n: int, deterministic: bool = False):
    """-> start(params, norm, hp, k_reset, k_opt) -> ActorState of n envs: reset, then the one actor
    init (`agent.start`) from the agent's saved normaliser statistics."""
    policy = make_policy(nets, deterministic)

    def start_(params: dict, norm: NormState, hp: HParams, k_reset: jax.Array,
               k_opt: jax.Array) -> ActorState:
        return start(policy, nets, params, env.reset_batch(k_reset, n), hp, k_opt, norm)

    return start_


def eval_steps(env: Env, nets: OptionCriticNets, deterministic: bool = False):
    """-> steps(actor, params, hp, keys [S]) -> (actor, (Transition [S, N], StepLog [S, N],
    physics {k: [S, N, ...]} of s_t)): S steps of `rollout(..., length=1)`, statistics frozen."""
    def steps(actor: ActorState, params: dict, hp: HParams, keys: jax.Array):
        def step(actor, key):
            phys = env.physics_batch(actor.env_state)  # s_t
            actor, tr, log = rollout(env, nets, params, hp, actor, key, 1, learn_stats=False,
                                     deterministic=deterministic)
            return actor, (jax.tree.map(lambda x: x[0], (tr, log)), phys)

        return jax.lax.scan(step, actor, keys)

    return steps


def make_evaluate(env: Env, nets: OptionCriticNets, episodes: int, max_steps: int,
                  deterministic: bool = False):
    """-> eval(params, norm, hp, rng): (Transition [T, E], StepLog [T, E], physics {k: [T, E, .]}).

    The actor starts from the agent's saved normaliser statistics (`norm`: the checkpoint's; the
    per-env discounted returns restart at 0), so observations are normalised as at the end of
    training; the statistics stay frozen during the evaluation (`learn_stats=False`).
    """
    start, steps = (eval_start(env, nets, episodes, deterministic),
                    eval_steps(env, nets, deterministic))

    def run(params: dict, norm: NormState, hp: HParams, rng: jax.Array):
        k_reset, k_opt, k_run = jax.random.split(rng, 3)
        actor = start(params, norm, hp, k_reset, k_opt)
        _, ((tr, log), phys) = steps(actor, params, hp, jax.random.split(k_run, max_steps))
        return tr, log, phys

    return run


_EVAL_CACHE: dict = {}


def _static_key(agent: SavedAgent) -> tuple:
    return tuple((k, str(v)) for k, v in to_dict(agent.config).items() if FIELD_KINDS[k] == "static")


def _compiled_eval(agent: SavedAgent, episodes: int, deterministic: bool):
    """The jitted eval program, cached per (static config, episodes, mode): repeated evaluations of
    runs with the same shapes (e.g. several seeds or eval seeds) compile once per process."""
    key = (_static_key(agent), episodes, deterministic)
    if key not in _EVAL_CACHE:
        _EVAL_CACHE[key] = jax.jit(make_evaluate(eval_env(agent), agent.nets, episodes,
                                                 agent.config.episode_length, deterministic))
    return _EVAL_CACHE[key]


def check_episodes(episodes: Any) -> None:
    """`--episodes`: an integer in [1, MAX_EPISODES]; else EvalError."""
    check_count(episodes, "--episodes", 1, MAX_EPISODES, error=EvalError)


def check_out(out_dir: str | Path, overwrite: bool, hint: str = OUT_HINT) -> None:
    """The evaluation folder `out_dir` can be written: new (and creatable), empty, or (with
    `overwrite`) an evaluation folder oc-jax wrote that no process is writing; else EvalError,
    with `hint` on how to get past it. Checked before the evaluation (the slow part)."""
    check_new_dir(out_dir, overwrite, what="evaluation folder", hint=hint, kinds=("eval",),
                  error=EvalError)


def evaluate(agent: SavedAgent, episodes: int = DEFAULT_EPISODES, deterministic: bool = False,
             seed: int = 0) -> EvalTrace:
    """Play `episodes` episodes with `agent` (device envs: in parallel, one per env; host envs:
    `evaluate_host`) -> numpy EvalTrace."""
    check_episodes(episodes)
    if is_host_env(agent.config.env):
        return evaluate_host(agent, episodes, deterministic, seed)
    params, hp = agent.params, agent.config.hparams()
    run = _compiled_eval(agent, episodes, deterministic)
    tr, log, phys = run(params, agent.norm, hp, jax.random.PRNGKey(seed))
    probs = make_policy(agent.nets, deterministic).probs(params, tr.next_obs, tr.next_q,
                                                         hp.epsilon, agent.nets.active(hp))
    tr, log, phys, probs = jax.device_get((tr, log, phys, probs))
    per_episode = render_spec(agent.config.env).per_episode  # as each episode started: [E, ...]
    phys = {k: (v[0] if k in per_episode else v) for k, v in phys.items()}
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


_HOST_EVAL: dict = {}


def _host_programs(agent: SavedAgent, pool: Any, deterministic: bool):
    """(HostEnv, jitted start, jitted steps) for host evaluation, cached per static config and
    pool sizes (the HostEnv re-attached to each evaluation's pool): repeated evaluations compile
    once per process."""
    from oc_jax.envs.host_env import HostEnv  # start-up: gymnasium, host envs only

    key = (_static_key(agent), pool.observation_size, pool.action_size,
           tuple(pool.episode_info_keys), deterministic)
    if key not in _HOST_EVAL:
        env = HostEnv(pool, probe=True)
        _HOST_EVAL[key] = (env, jax.jit(eval_start(env, agent.nets, 1, deterministic)),
                           jax.jit(eval_steps(env, agent.nets, deterministic)))
    env, start, steps = _HOST_EVAL[key]
    env.attach(pool)
    return start, steps


def evaluate_host(agent: SavedAgent, episodes: int = DEFAULT_EPISODES, deterministic: bool = False,
                  seed: int = 0, env: Any | None = None) -> EvalTrace:
    """Host envs (PyFlyt, gym:): `episodes` episodes one after another on one env of a host pool
    (`env`: a 1-env `HostVecEnv` to use instead of a new one), `HOST_CHUNK` steps of the training
    rollout per compiled call. PyFlyt: physics holds the drone position of s_t [T, E, 3] and each
    episode's waypoints `targets` [E, K, 3] as it started."""
    from oc_jax.envs.host_pool import HostVecEnv  # start-up: gymnasium, host envs only

    check_episodes(episodes)
    cfg = agent.config
    params, hp = agent.params, cfg.hparams()
    pool = HostVecEnv(cfg.env, 1, cfg.episode_length) if env is None else env
    try:
        start, steps = _host_programs(agent, pool, deterministic)
        k_reset, k_opt, k_run = jax.random.split(jax.random.PRNGKey(seed), 3)
        actor = start(params, agent.norm, hp, k_reset, k_opt)
        chunks, ended, c = [], 0, 0
        while ended < episodes and c * HOST_CHUNK < episodes * cfg.episode_length:
            actor, out = steps(actor, params, hp, jax.random.split(jax.random.fold_in(k_run, c),
                                                                   HOST_CHUNK))
            out = jax.device_get(out)
            chunks.append(out)
            ended += int(np.asarray(out[0][1].done).sum())
            c += 1
    finally:
        if env is None:
            pool.close()
    (tr, log), phys = jax.tree.map(lambda *x: np.concatenate(x)[:, 0], *chunks)  # [S, ...]
    return _episodes_trace(agent, make_policy(agent.nets, deterministic), hp, tr, log, phys,
                           episodes)


def _episodes_trace(agent: SavedAgent, policy: Policy, hp: HParams, tr: Any, log: Any,
                    phys: dict[str, np.ndarray], episodes: int) -> EvalTrace:
    """One env's step stream [S] cut at its episode ends into E episodes, padded to [T, E]."""
    done = np.asarray(log.done)
    ends = list(np.flatnonzero(done)[:episodes] + 1)
    if len(ends) < episodes:  # the step budget ran out: the last episode is cut short
        ends.append(len(done))
    spans = [(a, b) for a, b in zip([0] + ends[:-1], ends) if b > a]
    T, E = max(b - a for a, b in spans), len(spans)
    ret = np.asarray(log.episode_return)  # the env's return so far, including step t

    def pad(x: np.ndarray) -> np.ndarray:
        out = np.zeros((T, E) + x.shape[1:], x.dtype)
        for e, (a, b) in enumerate(spans):
            out[:b - a, e] = x[a:b]
        return out

    valid = pad(np.ones(len(done), bool))
    raw = pad(ret)
    reward = np.where(valid, np.diff(np.concatenate([np.zeros((1, E), raw.dtype), raw]), axis=0), 0.0)
    option, next_beta = pad(np.asarray(tr.option)), pad(np.asarray(tr.next_beta))
    probs = np.asarray(policy.probs(agent.params, jnp.asarray(pad(np.asarray(tr.next_obs))),
                                    jnp.asarray(pad(np.asarray(tr.next_q))), hp.epsilon,
                                    agent.nets.active(hp)))
    per_episode = render_spec(agent.config.env).per_episode  # as each episode started: [E, ...]
    physics = {k: (np.stack([np.asarray(v)[a] for a, _ in spans]) if k in per_episode
                   else pad(np.asarray(v))) for k, v in phys.items()}
    return EvalTrace(
        option=option, beta=np.take_along_axis(next_beta, option[..., None], -1)[..., 0],
        next_beta=next_beta, option_probs=probs,
        option_terminated=pad(np.asarray(tr.option_terminated)),
        option_ended=pad(np.asarray(log.option_ended)) & valid,
        option_duration=pad(np.asarray(log.option_duration)), reward=reward,
        done=pad(done), valid=valid,
        episode_return=np.array([ret[b - 1] for _, b in spans], np.float32),
        episode_length=np.array([np.asarray(log.episode_length)[b - 1] for _, b in spans],
                                np.int32), physics=physics)


def engine_of(config: Config) -> str | None:
    """The physics engine an agent's env runs on ("native", "mjx"; None: no choice of engine)."""
    return None if is_host_env(config.env) else resolve_physics(config.env, config.physics)


def run_eval(run_dir: str | Path, episodes: int = DEFAULT_EPISODES, deterministic: bool = False,
             seed: int = 0, agent_seed: int | None = None, out: str | Path | None = None,
             overwrite: bool = False, env: str | None = None,
             physics: str | None = None) -> dict[str, Any]:
    """`oc-jax eval`: load, evaluate, write (into RUN_DIR/eval unless `out`); -> eval.json's dict.
    `env`: evaluate in this env instead of the trained one; `physics`: on this engine (default:
    the run's for its own env, auto for another; `with_env`)."""
    check_episodes(episodes)
    out_dir = Path(out) if out is not None else Path(run_dir) / EVAL_DIR
    check_out(out_dir, overwrite)
    try:
        agent = load_agent(run_dir, agent_seed)
    except ConfigError as e:
        raise EvalError(f"run '{run_dir}': {e}") from None
    trained_env = agent.config.env
    if (env is not None and env != trained_env) or (physics is not None
                                                     and physics != agent.config.physics):
        target = trained_env if env is None else env
        default = agent.config.physics if target == trained_env else "auto"
        agent = with_env(agent, target, default if physics is None else physics)
    trace = evaluate(agent, episodes, deterministic, seed)
    # written into a marked temporary sibling, then swapped in whole (folders.staged_folder)
    with staged_folder(out_dir, "eval", overwrite, "evaluation folder", EvalError) as tmp:
        summary = write_eval(agent, trace, tmp, {"run_dir": str(run_dir), "seed": seed,
                                                 "deterministic": deterministic,
                                                 "trained_env": trained_env,
                                                 "physics": engine_of(agent.config)})
    summary["out_dir"] = str(out_dir)
    return summary
