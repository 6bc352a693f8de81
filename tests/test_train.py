"""The training program: probe critic values, seed equivalences, determinism, learning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.core.config import Config
from oc_jax.core.rollout import rollout
from oc_jax.core.train import make_train, seed_keys

PROBE = dict(env="probe_constant", num_options=2, num_envs=4, horizon=64, num_minibatches=4,
             update_epochs=4, hidden_sizes=(16, 16), iters_per_chunk=4)


def test_probe_critic_learns_discounted_value_with_truncation_bootstrap():
    """Reward 1 forever, time limit 5: Q = 1/(1-gamma) = 2 only if truncation bootstraps."""
    cfg = Config(**PROBE, gamma=0.5, lr=3e-3, total_steps=64 * 60, episode_length=5)
    tr = make_train(cfg)
    state, metrics = jax.jit(tr.train)(jax.random.PRNGKey(0), cfg.hparams())
    obs = jax.random.uniform(jax.random.PRNGKey(1), (256, 2), minval=-1, maxval=1)
    q = np.asarray(tr.nets.q(state.params, obs))
    np.testing.assert_allclose(q.mean(), 2.0, atol=0.1)
    assert q.std() < 0.2


def test_probe_counter_transitions_never_cross_episode_boundaries():
    cfg = Config(**{**PROBE, "env": "probe_counter"}, total_steps=64, episode_length=7)
    tr = make_train(cfg)
    hp = cfg.hparams()
    state = jax.jit(tr.init)(jax.random.PRNGKey(0), hp)
    _, t, _ = jax.jit(lambda s: rollout(tr.env, tr.nets, s.params, hp, s.actor,
                                        jax.random.PRNGKey(1), 30))(state)
    np.testing.assert_array_equal(t.next_obs[..., 0], t.obs[..., 0] + 1)  # s_{t+1} is s_t's successor
    np.testing.assert_array_equal(np.asarray(t.truncated), np.asarray(t.next_obs[..., 0] == 7))
    assert not np.asarray(t.terminated).any()


def test_reset_pool_keeps_episode_bookkeeping():
    """reset_pool=True only changes where new episodes start: on the counter probe (rewards ignore
    the start state) a rollout's transitions and episode statistics equal the per-step reset's."""
    out = {}
    for pool in (False, True):
        cfg = Config(**{**PROBE, "env": "probe_counter"}, total_steps=64, episode_length=7,
                     reset_pool=pool)
        tr, hp = make_train(cfg), cfg.hparams()
        out[pool] = jax.device_get(jax.jit(lambda k: rollout(
            tr.env, tr.nets, tr.init(k, hp).params, hp, tr.init(k, hp).actor,
            jax.random.PRNGKey(1), 30))(jax.random.PRNGKey(0)))
    (_, t_pool, log_pool), (_, t_ref, log_ref) = out[True], out[False]
    np.testing.assert_array_equal(t_pool.next_obs[..., 0], t_ref.next_obs[..., 0])
    np.testing.assert_array_equal(t_pool.truncated, t_ref.truncated)
    np.testing.assert_array_equal(log_pool.episode_return, log_ref.episode_return)
    assert (t_pool.obs[..., 1] != t_ref.obs[..., 1]).any()  # new episodes start elsewhere

def _run(cfg, keys):
    tr = make_train(cfg)
    return jax.jit(jax.vmap(tr.train, in_axes=(0, None)))(keys, cfg.hparams())


def test_vmapped_seeds_equal_separate_runs_and_same_seed_is_deterministic():
    cfg = Config(**PROBE, total_steps=64 * 4)
    keys = seed_keys(3, 3)
    _, m_vmapped = _run(cfg, keys)
    for i in range(3):
        _, m_alone = _run(cfg, keys[i : i + 1])
        for k in ("loss/critic", "loss/policy", "loss/termination", "episode_return", "adv/mean"):
            np.testing.assert_allclose(m_vmapped[k][i], m_alone[k][0], rtol=1e-4, atol=1e-5)
    _, m_again = _run(cfg, keys)
    for k in m_vmapped:
        np.testing.assert_array_equal(np.asarray(m_vmapped[k]), np.asarray(m_again[k]))
    assert not np.allclose(m_vmapped["loss/critic"][0], m_vmapped["loss/critic"][1])


def test_hyperparameters_vmap_through_one_program():
    cfg = Config(**PROBE, total_steps=64 * 2)
    tr = make_train(cfg)
    hp = cfg.hparams()
    hps = jax.tree.map(lambda x: jnp.stack([x, x]), hp).replace(lr=jnp.asarray([1e-4, 1e-2]))
    keys = jnp.stack([jax.random.PRNGKey(0)] * 2)
    _, m = jax.jit(jax.vmap(tr.train))(keys, hps)
    assert not np.allclose(m["loss/critic"][0, -1], m["loss/critic"][1, -1])
    _, m_lo = jax.jit(tr.train)(keys[0], hp.replace(lr=jnp.float32(1e-4)))
    np.testing.assert_allclose(m["loss/critic"][0], m_lo["loss/critic"], rtol=1e-4, atol=1e-6)


def test_train_state_types_are_stable_so_chunks_do_not_recompile():
    cfg = Config(**PROBE, total_steps=64 * 4)
    tr = make_train(cfg)
    hp = cfg.hparams()
    s0 = jax.eval_shape(tr.init, jax.random.PRNGKey(0), hp)
    s1, _ = jax.eval_shape(tr.train_chunk, s0, hp)
    assert jax.tree.structure(s0) == jax.tree.structure(s1)
    assert jax.tree.leaves(s0) == jax.tree.leaves(s1)


@pytest.mark.slow  # a learning check (~1.5 min on 2 cores): kept out of the timed default suite
def test_inverted_pendulum_one_option_learns():
    """Measured (seed 0, 2-core CPU): return ~5 at the first update and ~177 after 40,960 steps."""
    cfg = Config(env="inverted_pendulum", num_options=1, total_steps=2048 * 20, num_envs=8,
                 horizon=2048, num_minibatches=32, lr=3e-4, iters_per_chunk=20)
    _, m = _run(cfg, seed_keys(0, 1))
    ret = np.asarray(m["episode_return"][0])
    assert ret[0] < 15
    assert np.nanmean(ret[-3:]) > 50, ret


PADDED_KS = (1, 3)  # both leave inactive slots in the 4-wide program


@pytest.mark.parametrize("option_policy", [
    "epsilon_greedy", pytest.param("softmax", marks=pytest.mark.slow)])  # ~100 s CPU each
def test_padded_program_runs_each_option_count_as_its_plain_program(option_policy):
    """One program 4 options wide, with k = 1 and 3 active options vmapped: each k's metrics equal
    the plain k-option program's (same key: same init, same option draws), the [O] statistics read
    0 / NaN beyond k, and inactive parameters stay bit-identical to their init."""
    from oc_jax.core.analysis import PER_OPTION_KEYS, cut_options

    base = dict({k: v for k, v in PROBE.items() if k != "num_options"}, env="probe_counter",
                episode_length=9, total_steps=64 * 3, epsilon=0.5,
                option_policy=option_policy)
    padded = Config(**base, num_options=4, max_options=4)
    tr = make_train(padded)
    key = jax.random.PRNGKey(7)
    hp = jax.tree.map(lambda *x: jnp.stack(x), *[padded.replace(num_options=k).hparams()
                                                 for k in PADDED_KS])
    keys = jnp.stack([key] * len(PADDED_KS))
    init = jax.jit(jax.vmap(tr.init))(keys, hp)
    state, m = jax.jit(jax.vmap(lambda s, h: tr.train_chunk(s, h)))(init, hp)
    state, m = jax.device_get((state, m))
    for i, k in enumerate(PADDED_KS):
        plain = Config(**base, num_options=k)
        ptr = make_train(plain)
        _, m_plain = jax.device_get(jax.jit(ptr.train_chunk)(jax.jit(ptr.init)(key, plain.hparams()),
                                                            plain.hparams()))
        mine = cut_options({n: v[i] for n, v in m.items()}, k, axis=1)
        assert set(mine) == set(m_plain)
        for n in m_plain:
            np.testing.assert_allclose(np.asarray(mine[n], float), np.asarray(m_plain[n], float),
                                       rtol=2e-4, atol=1e-5, err_msg=f"k={k} {n}")
        usage = m["option_usage"][i]  # [iters, 4]
        assert np.all(usage[:, k:] == 0) and np.allclose(usage[:, :k].sum(-1), 1.0)
        assert np.all(np.isnan(m["option_beta"][i][:, k:]))
        for group in ("policy", "termination"):  # inactive slots: bit-identical to their init
            for a, b in zip(jax.tree.leaves(state.params[group]), jax.tree.leaves(init.params[group])):
                np.testing.assert_array_equal(a[i, k:], np.asarray(b)[i, k:])
        q_kernel = state.params["critic"]["params"]["q"]["Dense_2"]["kernel"][i]
        np.testing.assert_array_equal(q_kernel[:, k:],
                                      np.asarray(init.params["critic"]["params"]["q"]["Dense_2"]
                                                 ["kernel"])[i][:, k:])
    # diag/* per-option keys are logged only with config `diagnostics` (off here)
    assert {k for k in PER_OPTION_KEYS if not k.startswith("diag/")} <= set(m)
