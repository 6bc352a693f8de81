"""Host adapter (oc_jax/envs/host.py, oc_jax/run/host_train.py): same learner, host-stepped envs."""

import importlib.util
import json

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces

from oc_jax.core.config import Config, ConfigError
from oc_jax.core.rollout import rollout
from oc_jax.core.train import make_train, seed_keys
from oc_jax.envs.base import initial_state, wrap
from oc_jax.envs.host import HostEnvError, HostVecEnv
from oc_jax.envs.probe import ConstantRewardEnv
from oc_jax.envs.registry import is_host_env, known_envs
from oc_jax.run.host_train import HostTrainer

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


def host_trainer(config, make, name="toy"):
    return HostTrainer(config, env=HostVecEnv(name, config.num_envs, make=make))


# --- tests ---------------------------------------------------------------------------------------
def test_host_names_validate():
    assert is_host_env("gym:InvertedPendulum-v5") and is_host_env("pyflyt:QuadX-Waypoints-v4")
    assert not is_host_env("inverted_pendulum") and not is_host_env("gym:")
    assert "walker2d" in known_envs() and "gym:Walker2d-v5" not in known_envs()
    assert Config(env="gym:Walker2d-v5").env == "gym:Walker2d-v5"
    with pytest.raises(ConfigError, match="num_seeds"):
        HostTrainer(Config(**SMALL, env="gym:InvertedPendulum-v5", num_seeds=2))


def test_unsupported_spaces_error():
    class DiscreteEnv(ConstObsGym):
        action_space = spaces.Discrete(3)

    with pytest.raises(HostEnvError, match="only Box observation and Box action"):
        HostVecEnv("toy", 1, make=lambda: DiscreteEnv(5))


def test_host_and_device_give_identical_updates():
    """Same seed, same observations -> same transitions, same update, same params (2 updates)."""
    config = Config(**SMALL, env="probe_constant")
    hp = config.hparams()
    dev = make_train(config, env=wrap(ConstObsDevice(), config.episode_length))
    host = host_trainer(config, lambda: ConstObsGym(config.episode_length))
    key = seed_keys(0, 1)[0]

    d_state = jax.jit(dev.init)(key, hp)
    h_state = host.init(key)
    np.testing.assert_array_equal(np.asarray(d_state.actor.option), h_state.option)
    for leaf_d, leaf_h in zip(jax.tree.leaves(d_state.params), jax.tree.leaves(h_state.params)):
        np.testing.assert_array_equal(leaf_d, leaf_h)

    d_iter = jax.jit(dev.iteration)
    for _ in range(2):
        _, k_roll, k_upd = jax.random.split(d_state.rng, 3)
        _, d_tr, d_log = rollout(dev.env, dev.nets, d_state.params, hp, d_state.actor,
                                 k_roll, config.rollout_length)
        d_state, d_metrics = d_iter(d_state, hp)
        h_state, h_metrics, ro = host.iteration(h_state)
        for name in ("option", "terminated", "truncated", "option_terminated"):
            np.testing.assert_array_equal(getattr(d_tr, name), getattr(ro.transitions, name), name)
        for name in ("obs", "action", "log_prob", "reward", "next_obs", "next_q", "next_beta"):
            np.testing.assert_allclose(getattr(d_tr, name), getattr(ro.transitions, name),
                                       rtol=1e-5, atol=1e-6, err_msg=name)
        assert ro.transitions.truncated.any()  # episodes of 7 steps end inside the horizon
        np.testing.assert_array_equal(d_log.done, ro.log.done)
        np.testing.assert_allclose(d_metrics["episode_return"], h_metrics["episode_return"])
        assert int(d_metrics["env_steps"]) == int(h_metrics["env_steps"])
    for leaf_d, leaf_h in zip(jax.tree.leaves(d_state.params), jax.tree.leaves(h_state.params)):
        np.testing.assert_allclose(leaf_d, leaf_h, rtol=1e-4, atol=1e-6)

    # the very same batch through the host's compiled update and the device's `update` -> same
    from oc_jax.core.learner import update

    k = jax.random.PRNGKey(3)
    p_dev, _, _ = jax.jit(lambda p, o, tr, k, lr: update(dev.nets, p, o, tr, hp, k, 2, 4, lr_scale=lr))(
        d_state.params, d_state.opt_state, d_tr, k, np.float32(1.0))  # lr scale traced, as the host's
    p_host, _, _ = host._update_compiled(d_state.params, d_state.opt_state,
                                         jax.tree.map(np.asarray, d_tr),
                                         jax.tree.map(np.asarray, d_log), hp, k, np.float32(1.0))
    for a, b in zip(jax.tree.leaves(p_dev), jax.tree.leaves(p_host)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-8)  # two compiled programs: equal to rounding
    host.close()


def test_autoreset_and_bootstrap_boundaries():
    config = Config(**{**SMALL, "horizon": 40})
    host = host_trainer(config, CounterGym)
    state = host.init(seed_keys(0, 1)[0])
    state, _, ro = host.iteration(state)
    tr, log = ro.transitions, ro.log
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
    q = np.asarray(host.nets.q(state.params, jnp.asarray(tr.next_obs.reshape(-1, 2))))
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
        state, metrics, ro = host.iteration(state)
        crashed += int(ro.crashed.sum())
        t, i = np.argwhere(ro.crashed)[0] if ro.crashed.any() else (None, None)
        if t is not None:  # interrupted episode: truncated, zero reward, bootstraps from s_t
            assert ro.transitions.truncated[t, i] and not ro.transitions.terminated[t, i]
            assert ro.transitions.reward[t, i] == 0.0
            np.testing.assert_array_equal(ro.transitions.next_obs[t, i], ro.transitions.obs[t, i])
            if t + 1 < len(ro.crashed):
                assert ro.transitions.obs[t + 1, i][0] == 0  # the rebuilt env's first obs
    assert crashed == 1 and host.env.restarts == 1 and int(metrics["worker_restarts"]) == 1
    assert state.iteration == config.num_iterations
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
    from oc_jax.run import checkpoint

    trainer = HostTrainer(config)
    meta = checkpoint.read_meta(run_dir)
    shapes = trainer.env.snapshot_shapes(meta["env"])
    tree, meta = checkpoint.restore(run_dir, {
        "learner": trainer._learner_abstract(),
        "env": {k: jax.ShapeDtypeStruct(s, d) for k, (s, d) in shapes.items()}})
    trainer.close()
    return tree, meta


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
    assert meta["env"]["max_actions"] > 0  # episodes of 13 steps: the envs are mid-episode
    assert main(["train", "--resume", str(tmp_path / "b"), "--no-progress"]) == 0
    rows_a = (tmp_path / "a/metrics.jsonl").read_text()
    assert rows_a == (tmp_path / "b/metrics.jsonl").read_text() and len(rows_a.splitlines()) == 6
    (ta, ma), (tb, mb) = _final_host_state(tmp_path / "a", config), _final_host_state(tmp_path / "b",
                                                                                      config)
    assert ma["iteration"] == mb["iteration"] == 6 and ma["env"] == mb["env"]
    for x, y in zip(jax.tree.leaves(ta), jax.tree.leaves(tb)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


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

    real = HostTrainer.iteration

    def poisoned(self, state):
        state, metrics, ro = real(self, state)
        if state.iteration >= 3:
            metrics["loss/critic"] = np.asarray(np.nan, np.float32)
        return state, metrics, ro

    monkeypatch.setattr(HostTrainer, "iteration", poisoned)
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
    host = HostTrainer(config, env=env)
    state = host.init(seed_keys(0, 1)[0])
    events = []
    for _ in range(config.num_iterations):
        params_before = state.params
        state, metrics, ro = host.iteration(state)
        assert any(np.any(np.asarray(a) != np.asarray(b)) for a, b in
                   zip(jax.tree.leaves(params_before), jax.tree.leaves(state.params)))
        for t in np.flatnonzero(ro.crashed.all(axis=1)):
            events.append(t)
            tr = ro.transitions
            assert tr.truncated[t].all() and not tr.terminated[t].any() and (tr.reward[t] == 0).all()
            np.testing.assert_array_equal(tr.next_obs[t], tr.obs[t])
            if t + 1 < len(ro.crashed):
                assert (tr.obs[t + 1, :, 1] == 0).all()  # rebuilt envs start new episodes
    assert len(events) == 2 and host.env.restarts == 2 and int(metrics["worker_restarts"]) == 2
    assert not (tmp_path / "die").exists() and not (tmp_path / "hang").exists()
    assert state.iteration == config.num_iterations
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(state.params))
    host.close()


def test_reset_pool_is_rejected_for_host_envs_with_a_one_line_error():
    from oc_jax.run.host_train import check_host_config

    with pytest.raises(ConfigError, match=r"^config field 'reset_pool': must be false for host env") as e:
        check_host_config(Config(env="gym:InvertedPendulum-v5", reset_pool=True))
    assert "\n" not in str(e.value)
