"""losses.py against tiny numpy references, plus sign checks of the termination gradient."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.core import losses, selection

rng = np.random.default_rng(0)
B, O = 64, 3


def np_eps_greedy_probs(q, eps):
    p = np.full(q.shape, eps / q.shape[-1])
    p[np.arange(len(q)), q.argmax(-1)] += 1 - eps
    return p


def test_epsilon_greedy_value_matches_numpy():
    q = rng.normal(size=(B, O)).astype(np.float32)
    for eps in (0.0, 0.15, 1.0):
        ref = (np_eps_greedy_probs(q, eps) * q).sum(-1)
        probs = selection.epsilon_greedy_probs(jnp.asarray(q), eps)
        np.testing.assert_allclose(selection.option_value(jnp.asarray(q), probs), ref, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(selection.epsilon_greedy_probs(jnp.asarray(q), eps).sum(-1), 1.0,
                                   rtol=1e-6)


def test_select_option_frequencies():
    q = jnp.asarray([[0.0, 2.0, 1.0]])
    keys = jax.random.split(jax.random.PRNGKey(0), 20000)
    picks = jax.vmap(lambda k: selection.sample_epsilon_greedy(k, q, 0.3))(keys)[:, 0]
    freq = np.bincount(np.asarray(picks), minlength=3) / len(picks)
    np.testing.assert_allclose(freq, [0.1, 0.8, 0.1], atol=0.015)


def test_q_u_target_matches_numpy_with_terminal_and_truncation_masks():
    reward = rng.normal(size=B).astype(np.float32)
    terminated = rng.random(B) < 0.3
    option_term = rng.random(B) < 0.5
    next_q = rng.normal(size=(B, O)).astype(np.float32)
    next_beta = rng.random((B, O)).astype(np.float32)
    option = rng.integers(0, O, B)
    gamma, c = 0.9, 0.05
    ref = np.empty(B)
    for i in range(B):
        b = next_beta[i, option[i]]
        cont = (1 - b) * next_q[i, option[i]] + b * next_q[i].max()
        r_hat = reward[i] - c * option_term[i]
        ref[i] = r_hat if terminated[i] else r_hat + gamma * cont
    got = losses.q_u_target(jnp.asarray(reward), jnp.asarray(terminated), jnp.asarray(option_term),
                            jnp.asarray(next_q), jnp.asarray(next_beta), jnp.asarray(option),
                            gamma, c)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-6)


def test_ppo_clip_loss_matches_numpy():
    new, old = rng.normal(size=B).astype(np.float32), rng.normal(size=B).astype(np.float32)
    adv = rng.normal(size=B).astype(np.float32)
    ratio = np.exp(new - old)
    ref = -np.minimum(ratio * adv, np.clip(ratio, 0.8, 1.2) * adv)
    np.testing.assert_allclose(losses.ppo_clip_loss(new, old, adv, 0.2), ref, rtol=1e-5)


def test_termination_advantage_and_loss_match_numpy():
    next_q = rng.normal(size=(B, O)).astype(np.float32)
    option = rng.integers(0, O, B)
    eps, eta = 0.15, 0.01
    v = (np_eps_greedy_probs(next_q, eps) * next_q).sum(-1)
    ref_adv = next_q[np.arange(B), option] - v + eta
    q_j = jnp.asarray(next_q)
    v_jax = selection.option_value(q_j, selection.epsilon_greedy_probs(q_j, eps))
    adv = losses.termination_advantage(jnp.asarray(next_q), jnp.asarray(option), v_jax, eta)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-6)
    beta = rng.random(B).astype(np.float32)
    # beta * adv: adv's own error bound (rtol 1e-5, atol 1e-6 above) scaled by beta in [0, 1)
    np.testing.assert_allclose(losses.termination_loss(beta, adv), beta * ref_adv, rtol=1e-5, atol=1e-6)


def test_critic_loss_matches_numpy():
    q, t = rng.normal(size=B).astype(np.float32), rng.normal(size=B).astype(np.float32)
    np.testing.assert_allclose(losses.critic_loss(q, t), (t - q) ** 2, rtol=1e-5)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_termination_gradient_sign(sign):
    """A descent step lowers beta where Q - V + eta > 0 and raises it where < 0."""
    adv = jnp.full((8,), sign * 0.5)

    def loss(logit):
        return losses.termination_loss(jax.nn.sigmoid(logit), adv).mean()

    logit = jnp.zeros(8)
    new_logit = logit - 0.1 * jax.grad(loss)(logit)
    moved = jax.nn.sigmoid(new_logit) - jax.nn.sigmoid(logit)
    assert np.all(np.sign(np.asarray(moved)) == -sign)


def test_per_option_mean_own_samples_and_empty_option():
    values = jnp.asarray([1.0, 3.0, 5.0, 7.0])
    option = jnp.asarray([0, 0, 2, 2])
    means, counts = losses.per_option_mean(values, option, 3)
    np.testing.assert_allclose(means, [2.0, 0.0, 6.0])
    np.testing.assert_allclose(counts, [2, 0, 2])
    g = jax.grad(lambda v: losses.per_option_mean(v, option, 3)[0].sum())(values)
    np.testing.assert_allclose(g, [0.5, 0.5, 0.5, 0.5])
    w_means, w_counts = losses.per_option_mean(values, option, 3, weight=jnp.asarray([1., 0, 1, 1]))
    np.testing.assert_allclose(w_means, [1.0, 0.0, 6.0])
    np.testing.assert_allclose(w_counts, [1, 0, 2])
