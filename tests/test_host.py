"""Host envs (oc_jax/envs/host_pool.py, host_env.py, oc_jax/run/host_train.py): the pool stepped from
inside the one compiled rollout, same learner."""

import importlib.util
import json

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces

from oc_jax.core.config import Config, ConfigError
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.base import initial_state, wrap
from oc_jax.envs.host_pool import HostEnvError, HostVecEnv
from oc_jax.envs.probe import ConstantRewardEnv
from oc_jax.envs.registry import is_host_env, known_envs
from oc_jax.run import host_train
from oc_jax.run.drivers import HostDriver

SMALL = dict(num_options=2, num_envs=2, horizon=32, total_steps=64, update_epochs=2,
             num_minibatches=4, hidden_sizes=(16,), episode_length=7)
C = np.array([0.3, -0.7], np.float32)


# --- toy envs ------------------------------------------------------------------------------------
class ConstObsGym(gymnasium.Env):
    """Gymnasium twin of a constant-observation ConstantRewardEnv: obs C, reward 1, truncation."""

    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, limit: int):
        self.limit, self.t = limit, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return C.copy(), {}

    def step(self, action):
        self.t += 1
        return C.copy(), 1.0, False, self.t >= self.limit, {}


class ConstObsDevice(ConstantRewardEnv):
    def reset(self, rng):
        obs = jnp.asarray(C)
        return initial_state(obs, obs)


class CounterGym(gymnasium.Env):
    """obs [t, episode]: even episodes truncate at t=3, odd ones terminate at t=5; reward t."""

    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)

    def __init__(self):
        self.t, self.episode = 0, -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.episode = 0, self.episode + 1
        return self._obs(), {}

    def _obs(self):
        return np.array([self.t, self.episode], np.float32)

    def step(self, action):
        assert -2.0 <= float(action[0]) <= 2.0
        self.t += 1
        odd = self.episode % 2 == 1
        return self._obs(), float(self.t), odd and self.t == 5, (not odd) and self.t == 3, {}


CRASH = {"steps": 0, "at": 10}


class CrashingGym(CounterGym):
    """Raises once, on the CRASH["at"]-th step taken by any instance."""

    def step(self, action):
        CRASH["steps"] += 1
        if CRASH["steps"] == CRASH["at"]:
            raise RuntimeError("simulated worker crash")
        return super().step(action)


class Host:
    """A host program over a toy pool, stepped update by update, with each update's rollout."""

    def __init__(self, config, env):
        self.config, self.hp, self.env = config, config.hparams(), env
        self.prog = host_train.host_program(config, env)
        self.step = jax.jit(self.prog.trainer.iteration_rollout)

    def init(self, key):
        return self.prog.init(key, self.hp)

    def iteration(self, state):
        state, metrics, (tr, log) = self.step(state, self.hp)
        return state, jax.device_get(metrics), jax.device_get((tr, log))

    def close(self):
        self.env.close()


def host_trainer(config, make, name="toy"):
    return Host(config, HostVecEnv(name, config.num_envs, make=make))


# --- tests ---------------------------------------------------------------------------------------
def test_host_names_validate():
    assert is_host_env("gym:InvertedPendulum-v5") and is_host_env("pyflyt:QuadX-Waypoints-v4")
    assert not is_host_env("inverted_pendulum") and not is_host_env("gym:")
    assert "walker2d" in known_envs() and "gym:Walker2d-v5" not in known_envs()
    assert Config(env="gym:Walker2d-v5").env == "gym:Walker2d-v5"
    with pytest.raises(ConfigError, match="num_seeds"):
        HostDriver(Config(**SMALL, env="gym:InvertedPendulum-v5", num_seeds=2))


def test_unsupported_spaces_error():
    class DiscreteEnv(ConstObsGym):
        action_space = spaces.Discrete(3)

    with pytest.raises(HostEnvError, match="only Box observation and Box action"):
        HostVecEnv("toy", 1, make=lambda: DiscreteEnv(5))


def test_host_env_through_the_callback_equals_the_same_env_on_device_bit_for_bit():
    """The constant-observation env as a JAX env and as a gymnasium env in the host pool: same
    seed -> the same init, transitions, metrics and parameters, bit for bit (3 updates), because
    both run the one compiled rollout and update."""
    config = Config(**SMALL, env="probe_constant")
    hp = config.hparams()
    dev = make_train(config, env=wrap(ConstObsDevice(), config.episode_length))
    host = host_trainer(config, lambda: ConstObsGym(config.episode_length))
    key = seed_keys(0, 1)[0]

    d_state = jax.jit(dev.init)(key, hp)
    h_state = host.init(key)
    d_step = jax.jit(dev.iteration_rollout)
    for _ in range(3):
        d_state, d_metrics, d_ro = jax.device_get(d_step(d_state, hp))
        h_state, h_metrics, h_ro = host.iteration(h_state)
        for x, y in zip(jax.tree.leaves(d_ro), jax.tree.leaves(h_ro)):
            np.testing.assert_array_equal(x, y)
        assert h_ro[0].truncated.any()  # episodes of 7 steps end inside the horizon
        for k, v in d_metrics.items():
            np.testing.assert_array_equal(v, h_metrics[k], err_msg=k)
        assert {"crashed_episodes", "worker_restarts"} <= set(h_metrics) - set(d_metrics)
    for x, y in zip(jax.tree.leaves((d_state.params, d_state.opt_state, d_state.actor.norm)),
                    jax.tree.leaves((h_state.params, h_state.opt_state, h_state.actor.norm))):
        np.testing.assert_array_equal(x, y)
    host.close()


def test_autoreset_and_bootstrap_boundaries():
    config = Config(**{**SMALL, "horizon": 40})
    host = host_trainer(config, CounterGym)
    state = host.init(seed_keys(0, 1)[0])
    state, _, (tr, log) = host.iteration(state)
    T, N = tr.reward.shape
    assert tr.terminated.any() and tr.truncated.any()
    for i in range(N):
        for t in range(T):
            s, s2 = tr.obs[t, i], tr.next_obs[t, i]
            assert s2[0] == s[0] + 1 and s2[1] == s[1]  # next_obs: same episode, one step on
            assert tr.reward[t, i] == s2[0]
            odd = s[1] % 2 == 1
            assert tr.terminated[t, i] == (odd and s2[0] == 5)
            assert tr.truncated[t, i] == ((not odd) and s2[0] == 3)
            done = tr.terminated[t, i] | tr.truncated[t, i]
            assert log.done[t, i] == done
            if done:
                assert not tr.option_terminated[t, i]
                assert log.episode_length[t, i] == s2[0]
                assert log.episode_return[t, i] == sum(range(1, int(s2[0]) + 1))
            if t + 1 < T:  # no transition across an episode boundary
                nxt = tr.obs[t + 1, i]
                if done:
                    assert nxt[0] == 0 and nxt[1] == s[1] + 1
                else:
                    np.testing.assert_array_equal(nxt, s2)
    # next_q / next_beta are evaluated at the true final obs, not the reset obs
    q = np.asarray(host.prog.trainer.nets.q(state.params, jnp.asarray(tr.next_obs.reshape(-1, 2))))
    assert q.shape == (T * N, config.num_options)
    host.close()


def test_action_rescaling():
    env = HostVecEnv("toy", 1, make=CounterGym)
    np.testing.assert_allclose(env.scale_action(np.array([[-5.0], [0.5], [1.0]])),
                               [[-2.0], [1.0], [2.0]])
    env.close()


def test_crashing_worker_is_restarted():
    CRASH["steps"] = 0
    config = Config(**{**SMALL, "horizon": 40, "total_steps": 80})
    host = host_trainer(config, CrashingGym)
    state = host.init(seed_keys(0, 1)[0])
    crashed = 0
    for _ in range(config.num_iterations):
        state, metrics, (tr, log) = host.iteration(state)
        crashed_at = log.info["crashed"]
        crashed += int(crashed_at.sum())
        t, i = np.argwhere(crashed_at)[0] if crashed_at.any() else (None, None)
        if t is not None:  # interrupted episode: truncated, zero reward, bootstraps from s_t
            assert tr.truncated[t, i] and not tr.terminated[t, i]
            assert tr.reward[t, i] == 0.0
            np.testing.assert_array_equal(tr.next_obs[t, i], tr.obs[t, i])
            if t + 1 < len(crashed_at):
                assert tr.obs[t + 1, i][0] == 0  # the rebuilt env's first obs
    assert crashed == 1 and host.env.restarts == 1 and int(metrics["worker_restarts"]) == 1
    assert int(state.iteration) == config.num_iterations
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(state.params))
    host.close()


def _run(config, tmp_path):
    from oc_jax.report.plots import plot_curve
    from oc_jax.run.metrics import read_metrics
    from oc_jax.run.runner import run

    summary = run(config, tmp_path / "run", progress=False, curve=plot_curve)
    for f in ("config.yaml", "metrics.jsonl", "summary.json", "reward_curve.png"):
        assert (tmp_path / "run" / f).is_file(), f
    rows = read_metrics(tmp_path / "run")
    assert len(rows) == config.num_iterations
    assert rows[-1]["env_steps"] == config.num_iterations * config.horizon
    assert {"episode_return", "option_usage", "loss/policy", "env_steps", "seed"} <= set(rows[0])
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["env"] == config.env
    return summary, rows


@pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="needs mujoco")
def test_gym_inverted_pendulum_run(tmp_path):
    config = Config(env="gym:InvertedPendulum-v5", num_envs=2, horizon=512, total_steps=2048,
                    update_epochs=2, num_minibatches=8, hidden_sizes=(32, 32))
    summary, rows = _run(config, tmp_path)
    assert sum(r["episodes"] for r in rows) > 0 and summary["final_return"][0] is not None


@pytest.mark.skipif(importlib.util.find_spec("PyFlyt") is None,
                    reason="PyFlyt not installed (pip install -e .[pyflyt])")
def test_pyflyt_waypoints_run(tmp_path):
    config = Config(env="pyflyt:QuadX-Waypoints-v4", num_envs=1, horizon=1000, total_steps=2000,
                    update_epochs=2, num_minibatches=10, hidden_sizes=(32, 32))
    env = HostVecEnv(config.env, 1)
    assert env.observation_size == 27 and env.action_size == 4
    np.testing.assert_allclose(env.action_high, [np.pi, np.pi, np.pi, 0.8])
    env.close()
    summary, rows = _run(config, tmp_path)
    assert "episode_num_targets_reached" in rows[0] and "episode_env_complete" in rows[0]
    assert any(r["episode_num_targets_reached"] is not None for r in rows)
    assert summary["host"]["env_versions"]["pyflyt"] == "0.29.0"


def test_missing_pyflyt_names_the_extra(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name.startswith("PyFlyt"):
            raise ImportError("No module named 'PyFlyt'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(HostEnvError, match=r"pip install -e \.\[pyflyt\]"):
        HostVecEnv("pyflyt:QuadX-Waypoints-v4", 1)


# --- checkpoints, resume, faults -----------------------------------------------------------------
PENDULUM = dict(env="gym:Pendulum-v1", num_options=2, num_envs=2, horizon=32, total_steps=32 * 6,
                update_epochs=2, num_minibatches=4, hidden_sizes=(16,), episode_length=13,
                iters_per_chunk=1, checkpoint_every=2)


def _final_host_state(run_dir, config):
    env = host_train.make_pool(config)
    state, pool_arrays, meta = host_train.read(host_train.host_program(config, env), run_dir, config)
    env.close()
    return (state, pool_arrays), meta


def test_host_resume_is_bit_identical(tmp_path):
    """Interrupted (mid-episode) then resumed through the CLI == uninterrupted: metrics and state."""
    from oc_jax.cli import main
    from oc_jax.run import checkpoint
    from oc_jax.run.runner import run

    config = Config(**PENDULUM)
    run(config, tmp_path / "a", progress=False)
    part = run(config, tmp_path / "b", progress=False, stop_after=3)
    assert part["interrupted"] == 0 and part["env_steps_per_seed"] == 3 * 32
    assert checkpoint.latest(tmp_path / "b") == 3
    meta = checkpoint.read_meta(tmp_path / "b")
    assert meta["pool"]["max_actions"] > 0  # episodes of 13 steps: the envs are mid-episode
    assert main(["train", "--resume", str(tmp_path / "b"), "--no-progress"]) == 0
    rows_a = (tmp_path / "a/metrics.jsonl").read_text()
    assert rows_a == (tmp_path / "b/metrics.jsonl").read_text() and len(rows_a.splitlines()) == 6
    (ta, ma), (tb, mb) = _final_host_state(tmp_path / "a", config), _final_host_state(tmp_path / "b",
                                                                                      config)
    assert ma["step"] == mb["step"] == 6 and ma["pool"] == mb["pool"]
    for x, y in zip(jax.tree.leaves(ta), jax.tree.leaves(tb)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("commit", ["2fb91cc", "28901ac"])
def test_a_host_checkpoint_written_before_the_schema_restores_through_the_legacy_reader(tmp_path,
                                                                                       commit):
    """tests/data/main_<commit>_host_run (one `state` item: {"env", "learner"}, meta "iteration"
    and "env"; 28901ac's with the agent part beside it): restored with its pool replayed, the
    learner's parameters the agent's."""
    import shutil
    from pathlib import Path

    from oc_jax.core.config import load
    from oc_jax.report.agent import load_agent
    from oc_jax.run import checkpoint

    run = tmp_path / "host_run"
    shutil.copytree(Path(__file__).parent / "data" / f"main_{commit}_host_run", run)
    config = load(run / "config.yaml")
    assert checkpoint.is_legacy(checkpoint.read_meta(run))
    pool = host_train.make_pool(config)
    try:
        prog = host_train.host_program(config, pool)
        state, pool_arrays, meta = host_train.read(prog, run, config)
        assert meta["step"] == int(state.iteration) == 2 and meta["env_steps"] == int(state.env_steps)
        assert pool_arrays["actions"].shape[1] == meta["pool"]["max_actions"]
        restored, _ = host_train.restore(prog, run, config)  # the pool replayed from its record
    finally:
        pool.close()
    agent = load_agent(run)
    for x, y in zip(jax.tree.leaves(restored.params), jax.tree.leaves(agent.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert restored.actor.env_state.obs.shape == (config.num_envs, 3)


def test_env_snapshot_replays_exactly_and_a_diverging_replay_fails_loudly():
    from functools import partial

    from host_toy_envs import UnseededWalk, Walk

    env = HostVecEnv("toy", 2, make=partial(Walk, 5))
    env.reset(3)
    rng = np.random.default_rng(0)
    for _ in range(7):  # env episodes of 5 steps: both mid-episode now
        env.step(rng.uniform(-1, 1, (2, 1)))
    arrays, meta = env.snapshot()
    assert meta["max_actions"] == 2
    twin = HostVecEnv("toy", 2, make=partial(Walk, 5))
    np.testing.assert_array_equal(twin.restore(arrays, meta), env._obs)
    for _ in range(6):
        a = rng.uniform(-1, 1, (2, 1))
        s, s2 = env.step(a), twin.step(a)
        for x, y in zip(s[:7], s2[:7]):
            np.testing.assert_array_equal(x, y)
    env.close(), twin.close()

    bad = HostVecEnv("toy", 1, make=UnseededWalk)
    bad.reset(0)
    bad.step(np.zeros((1, 1)))
    arrays, meta = bad.snapshot()
    with pytest.raises(HostEnvError, match="not deterministic given its reset seed and actions"):
        HostVecEnv("toy", 1, make=UnseededWalk).restore(arrays, meta)


def test_host_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    from oc_jax.run import checkpoint
    from oc_jax.run.loop import NumericalError
    from oc_jax.run.runner import run

    real = HostDriver.chunk

    def poisoned(self, state):
        state, metrics, finite = real(self, state)
        if int(state.iteration) >= 3:
            metrics["loss/critic"] = np.full((1, 1), np.nan, np.float32)
            finite = {**finite, "loss/critic": np.zeros(1, bool)}
        return state, metrics, finite

    monkeypatch.setattr(HostDriver, "chunk", poisoned)
    config = Config(**{**PENDULUM, "checkpoint_every": 1})
    with pytest.raises(NumericalError,
                       match=r"non-finite loss/critic for seed\(s\) \[0\] .* env step 96.*update 2 in"):
        run(config, tmp_path / "n", progress=False)
    assert checkpoint.latest(tmp_path / "n") == 2
    assert len((tmp_path / "n/metrics.jsonl").read_text().splitlines()) == 2


def test_async_worker_that_dies_or_hangs_is_restarted(tmp_path):
    """A worker process killed mid-step, then one that hangs past the timeout: the vector env is
    rebuilt each time, those episodes end truncated, and training goes on with the same learner."""
    from functools import partial

    from host_toy_envs import FaultyWalk

    (tmp_path / "die").touch()
    (tmp_path / "hang").touch()
    # a worker dies on step 5 of its first life; after the rebuild one hangs on step 12
    faults = (("die", str(tmp_path / "die"), 5), ("hang", str(tmp_path / "hang"), 12))
    config = Config(**{**SMALL, "horizon": 40, "total_steps": 80})
    env = HostVecEnv("toy", 2, vector="async", step_timeout=5.0, make=partial(FaultyWalk, faults))
    host = Host(config, env)
    state = host.init(seed_keys(0, 1)[0])
    events = []
    for _ in range(config.num_iterations):
        params_before = state.params
        state, metrics, (tr, log) = host.iteration(state)
        assert any(np.any(np.asarray(a) != np.asarray(b)) for a, b in
                   zip(jax.tree.leaves(params_before), jax.tree.leaves(state.params)))
        crashed = log.info["crashed"]
        for t in np.flatnonzero(crashed.all(axis=1)):
            events.append(t)
            assert tr.truncated[t].all() and not tr.terminated[t].any() and (tr.reward[t] == 0).all()
            np.testing.assert_array_equal(tr.next_obs[t], tr.obs[t])
            if t + 1 < len(crashed):
                assert (tr.obs[t + 1, :, 1] == 0).all()  # rebuilt envs start new episodes
    assert len(events) == 2 and host.env.restarts == 2 and int(metrics["worker_restarts"]) == 2
    assert not (tmp_path / "die").exists() and not (tmp_path / "hang").exists()
    assert int(state.iteration) == config.num_iterations
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(state.params))
    host.close()


def test_reset_pool_is_rejected_for_host_envs_with_a_one_line_error():
    from oc_jax.run.host_train import check_host_config

    with pytest.raises(ConfigError, match=r"^config field 'reset_pool': must be false for host env") as e:
        check_host_config(Config(env="gym:InvertedPendulum-v5", reset_pool=True))
    assert "\n" not in str(e.value)
