"""Env wrappers: termination vs truncation, fresh auto-resets, final_obs, episode stats, registry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.envs import UnknownEnvError, make_env, wrap
from oc_jax.envs.probe import CounterEnv


def run_steps(env, n, seed=0):
    state = env.reset(jax.random.PRNGKey(seed))
    step = jax.jit(env.step)
    out = []
    for _ in range(n):
        state = step(state, jnp.zeros(env.action_size))
        out.append(jax.device_get(state))
    return out


def test_termination_is_not_truncation_and_final_obs_is_kept():
    env = wrap(CounterEnv(terminate_at=3), episode_length=5)
    s = run_steps(env, 7)
    flags = [(bool(x.terminated), bool(x.truncated)) for x in s]
    assert flags == [(False, False), (False, False), (True, False)] * 2 + [(False, False)]
    assert s[2].final_obs[0] == 3.0 and s[2].obs[0] == 0.0  # true s_{t+1}; then a fresh episode
    assert s[2].info["episode_return"] == 1 + 2 + 3 and s[2].info["episode_length"] == 3
    assert s[3].info["episode_return"] == 1 and s[3].info["episode_length"] == 1


def test_time_limit_truncates_and_keeps_true_final_state():
    env = wrap(CounterEnv(terminate_at=0), episode_length=4)
    s = run_steps(env, 9)
    assert [bool(x.truncated) for x in s] == [False, False, False, True] * 2 + [False]
    assert not any(bool(x.terminated) for x in s)
    assert s[3].final_obs[0] == 4.0 and s[3].obs[0] == 0.0


def test_terminal_step_at_time_limit_is_termination_only():
    s = run_steps(wrap(CounterEnv(terminate_at=4), episode_length=4), 4)
    assert bool(s[3].terminated) and not bool(s[3].truncated)


def test_fresh_resets_differ_between_episodes():
    env = wrap(CounterEnv(terminate_at=2), episode_length=100)
    s = run_steps(env, 12)
    firsts = [float(x.obs[1]) for x in s if bool(x.terminated)]
    assert len(firsts) == 6 and len(set(firsts)) == 6  # brax's AutoResetWrapper would repeat one


def test_reset_pool_draws_fresh_states_once_per_rollout():
    """reset_pool: episodes restart from the state drawn at begin_rollout, a new one per rollout; the
    episode bookkeeping is the per-step reset's (same flags, returns, final_obs)."""
    pooled, plain = (wrap(CounterEnv(terminate_at=3), episode_length=100, reset_pool=p) for p in (1, 0))
    begin, step = jax.jit(pooled.begin_rollout), jax.jit(pooled.step)
    state, starts, rows = pooled.reset(jax.random.PRNGKey(0)), [], []
    for _ in range(4):  # 4 rollouts of 3 steps: one episode ends in each
        state = begin(state)
        pool_obs = float(state.info["reset_pool"]["obs"][1])
        for _ in range(3):
            state = step(state, jnp.zeros(1))
            rows.append(jax.device_get(state))
        assert bool(rows[-1].terminated) and float(rows[-1].obs[1]) == pool_obs  # restarted from it
        starts.append(pool_obs)
    assert len(set(starts)) == 4  # fresh per rollout
    ref = run_steps(plain, 12)
    for a, b in zip(rows, ref):
        assert (bool(a.terminated), bool(a.truncated)) == (bool(b.terminated), bool(b.truncated))
        assert float(a.final_obs[0]) == float(b.final_obs[0]) and float(a.obs[0]) == float(b.obs[0])
        assert float(a.info["episode_return"]) == float(b.info["episode_return"])
    # without a begin_rollout call the pool drawn at reset is used (still not the episode's own start)
    s0 = pooled.reset(jax.random.PRNGKey(1))
    s3 = jax.device_get([s0 := step(s0, jnp.zeros(1)) for _ in range(3)][-1])
    assert float(s3.obs[1]) != float(pooled.reset(jax.random.PRNGKey(1)).obs[1])


def test_unknown_env_lists_known_names():
    with pytest.raises(UnknownEnvError, match="unknown env 'cartpole': known envs are .*inverted_pendulum"):
        make_env("cartpole")


@pytest.mark.slow  # MJX compiles for ~45 s on a 2-core CPU; test_tasks checks the v5 tasks' contract
def test_mjx_inverted_pendulum_flags_dtypes_and_fresh_reset():
    env = make_env("inverted_pendulum", episode_length=1000)
    assert (env.observation_size, env.action_size) == (4, 1)
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    s0 = reset(jax.random.split(jax.random.PRNGKey(0), 4))
    s = s0
    ends = []
    for _ in range(40):  # full push to one side: the pole falls within a few dozen steps
        s = step(s, jnp.ones((4, 1)))
        ends.append(np.asarray(s.terminated))
        if np.all(np.any(ends, 0)):
            break
    assert np.all(np.any(ends, 0)), "pendulum should terminate under a constant push"
    assert s.terminated.dtype == jnp.bool_ and s.truncated.dtype == jnp.bool_
    # types must not drift between reset and step, or a jitted loop would recompile
    assert jax.tree.structure(s0) == jax.tree.structure(s)
    for a, b in zip(jax.tree.leaves(s0), jax.tree.leaves(s)):
        assert a.dtype == b.dtype and a.shape == b.shape and a.weak_type == b.weak_type


# --- every brax MJX port: build, reset, 10 vmapped steps (one compiled program per env) -------------

from oc_jax.envs.brax_ports import BRAX_ENVS  # noqa: E402
from oc_jax.envs.registry import env_sizes, known_envs  # noqa: E402

NEVER_TERMINATE = ("halfcheetah", "humanoidstandup", "reacher", "pusher")  # brax's done is always 0


def check_brax_env(name: str, n: int = 3, steps: int = 10, limit: int = 4) -> None:
    """reset + `steps` random-action steps of `n` vmapped copies under TimeLimit(`limit`): sizes match
    BRAX_ENVS, outputs are finite, flags are bool, and a step is truncated exactly when the episode
    reached `limit` steps without terminating (never both)."""
    env = make_env(name, episode_length=limit)
    obs_size, act_size = BRAX_ENVS[name]
    assert (env.observation_size, env.action_size) == (obs_size, act_size)

    @jax.jit
    def play(keys, actions):
        s0 = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.reward, s.terminated, s.truncated, s.final_obs)

        return s0.obs, jax.lax.scan(body, s0, actions)[1]

    key_r, key_a = jax.random.split(jax.random.PRNGKey(0))
    actions = jax.random.uniform(key_a, (steps, n, act_size), minval=-1.0, maxval=1.0)
    obs0, (obs, rew, term, trunc, fin) = jax.device_get(play(jax.random.split(key_r, n), actions))
    assert obs0.shape == (n, obs_size) and obs.shape == fin.shape == (steps, n, obs_size)
    assert rew.shape == term.shape == trunc.shape == (steps, n)
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    for a in (obs0, obs, rew, fin):
        assert np.all(np.isfinite(a)), name
    expected, count = np.zeros_like(trunc), np.zeros(n, int)
    for t in range(steps):
        count += 1
        expected[t] = (count == limit) & ~term[t]
        count[term[t] | expected[t]] = 0
    np.testing.assert_array_equal(trunc, expected)
    assert not np.any(term & trunc)
    live = ~(term | trunc)
    assert np.array_equal(obs[live], fin[live])  # final_obs differs only where an episode ended
    if name in NEVER_TERMINATE:
        assert not term.any()


def test_registry_lists_every_brax_port_with_sizes():
    assert set(BRAX_ENVS) <= set(known_envs())
    assert env_sizes("hopper") == (11, 3) and env_sizes("no_such_env") is None


@pytest.mark.slow  # ~1 min of MJX compile; the default suite's brax port is inverted_pendulum (above)
def test_mjx_hopper_build_reset_step():
    check_brax_env("hopper")


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in BRAX_ENVS if n != "hopper"])
def test_mjx_brax_port_build_reset_step(name):
    check_brax_env(name)
