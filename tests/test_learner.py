"""The masked all-options update equals a per-option loop (Algorithm 1, lines 17-22), and the flat
update equals the per-leaf optimizer."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from oc_jax.core import losses
from oc_jax.core.config import Config
from oc_jax.core.learner import (
    FlatGroups,
    flat_sgd_step,
    init_opt_state,
    make_optimizer,
    prepare,
    update,
)
from oc_jax.core.networks import gaussian_log_prob, make_networks
from oc_jax.core.rollout import Transition

D, A, O, B = 3, 2, 3, 48


def random_minibatch(seed, present_options=(0, 1, 2)):
    r = np.random.default_rng(seed)
    option = r.choice(present_options, B)
    return losses.LossInputs(
        obs=jnp.asarray(r.normal(size=(B, D)), jnp.float32),
        next_obs=jnp.asarray(r.normal(size=(B, D)), jnp.float32),
        option=jnp.asarray(option, jnp.int32),
        action=jnp.asarray(r.normal(size=(B, A)), jnp.float32),
        log_prob=jnp.asarray(r.normal(size=B) - 2.0, jnp.float32),
        terminated=jnp.asarray(r.random(B) < 0.2),
        advantage=jnp.asarray(r.normal(size=B), jnp.float32),
        target=jnp.asarray(r.normal(size=B), jnp.float32),
        q_old=jnp.asarray(r.normal(size=B), jnp.float32),
        termination_advantage=jnp.asarray(r.normal(size=B), jnp.float32),
        next_q=jnp.asarray(r.normal(size=(B, O)), jnp.float32),
        next_beta=jnp.asarray(r.random(B), jnp.float32),
    )


def setup(present_options=(0, 1, 2)):
    cfg = Config(env="probe_constant", num_options=O, horizon=64, num_envs=4, total_steps=64,
                 num_minibatches=1, ent_coef=0.01, max_grad_norm=0.3)
    hp = cfg.hparams()
    nets = make_networks(O, A, (16, 16))
    params = nets.init(jax.random.PRNGKey(1), D)
    # make the options differ, so a mix-up between them would show
    params = jax.tree.map(lambda x: x + 0.1 * jax.random.normal(jax.random.PRNGKey(2), x.shape),
                          params)
    return hp, nets, params, init_opt_state(params, hp), random_minibatch(3, present_options)


def loop_update(nets, params, opt_state, mb, hp):
    """Reference: for each option, its own losses on its own samples (numpy boolean indexing),
    its own optimizer step for pi_w and beta_w; the critic steps once on the summed loss."""
    tx = make_optimizer(hp)
    tx_update = jax.jit(tx.update)  # jitted pieces: the same math as eager, without op-by-op dispatch
    sl = lambda tree, w: jax.tree.map(lambda x: x[w], tree)  # noqa: E731
    new_params = jax.tree.map(lambda x: x, params)
    new_state = jax.tree.map(lambda x: x, opt_state)
    critic_grad = jax.tree.map(jnp.zeros_like, params["critic"])
    opt = np.asarray(mb.option)
    for w in range(O):
        idx = np.nonzero(opt == w)[0]
        if len(idx) == 0:
            continue
        sub = jax.tree.map(lambda x: x[idx], mb)

        def loss_w(p):
            mean, log_std = nets.pi(p, sub.obs)
            lp = gaussian_log_prob(sub.action, mean[:, w], log_std[w])
            pg = losses.ppo_clip_loss(lp, sub.log_prob, sub.advantage, hp.clip_eps).mean()
            ent = jnp.sum(log_std[w] + 0.5 * jnp.log(2 * jnp.pi * jnp.e))
            live = ~np.asarray(sub.terminated)
            beta = nets.beta(p, sub.next_obs)[:, w]
            term = jnp.sum(jnp.where(live, beta * sub.termination_advantage, 0.0)) / max(live.sum(), 1)
            vf = jnp.mean((sub.target - nets.q(p, sub.obs)[:, w]) ** 2)
            return pg - hp.ent_coef * ent + term + vf

        g = jax.jit(jax.grad(loss_w))(params)
        for k in ("policy", "termination"):
            if k == "termination" and not (~np.asarray(sub.terminated)).any():
                continue
            upd, st = tx_update(sl(g[k], w), sl(opt_state[k], w), sl(params[k], w))
            p_w = optax.apply_updates(sl(params[k], w), upd)
            new_params[k] = jax.tree.map(lambda full, x: full.at[w].set(x), new_params[k], p_w)
            new_state[k] = jax.tree.map(lambda full, x: full.at[w].set(x), new_state[k], st)
        critic_grad = jax.tree.map(jnp.add, critic_grad, g["critic"])
    upd, new_state["critic"] = tx_update(critic_grad, opt_state["critic"], params["critic"])
    new_params["critic"] = optax.apply_updates(params["critic"], upd)
    return new_params, new_state


def sgd_step(nets, params, opt_state, mb, hp):
    """One minibatch of `update`'s scan on parameter trees (`flat_sgd_step` between a ravel and an
    unravel)."""
    fg = FlatGroups.of(params)
    p, s, m = flat_sgd_step(nets, fg, fg.flat(params), fg.flat_state(opt_state), mb, hp)
    return fg.tree(p), fg.tree_state(s), m


def assert_trees_close(a, b, **kw):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


def test_masked_update_equals_per_option_loop():
    hp, nets, params, opt_state, mb = setup()
    p_masked, s_masked, _ = jax.jit(lambda p, s, m: sgd_step(nets, p, s, m, hp))(params, opt_state, mb)
    p_loop, s_loop = loop_update(nets, params, opt_state, mb, hp)
    assert_trees_close(p_masked, p_loop, rtol=2e-5, atol=1e-6)
    assert_trees_close(s_masked, s_loop, rtol=2e-5, atol=1e-6)


def test_option_without_samples_keeps_params_and_optimizer_state():
    hp, nets, params, opt_state, mb = setup(present_options=(0, 2))
    # two steps, so Adam momentum from step 1 would move a starved option at step 2
    step = jax.jit(lambda p, s, m: sgd_step(nets, p, s, m, hp))
    p, s, _ = step(params, opt_state, mb)
    p, s, _ = step(p, s, random_minibatch(4, (0, 2)))
    for k in ("policy", "termination"):
        for new, old in zip(jax.tree.leaves(p[k]), jax.tree.leaves(params[k])):
            np.testing.assert_array_equal(np.asarray(new[1]), np.asarray(old[1]))
            assert not np.allclose(np.asarray(new[0]), np.asarray(old[0]))
        for new, old in zip(jax.tree.leaves(s[k]), jax.tree.leaves(opt_state[k])):
            np.testing.assert_array_equal(np.asarray(new[1]), np.asarray(old[1]))
    assert np.all(np.isfinite(np.concatenate([np.ravel(x) for x in jax.tree.leaves(p)])))


def test_update_runs_epochs_and_minibatches_and_is_finite():
    hp, nets, params, opt_state, _ = setup()
    r = np.random.default_rng(5)
    T, N = 8, 4
    tr = Transition(
        obs=jnp.asarray(r.normal(size=(T, N, D)), jnp.float32),
        option=jnp.asarray(r.integers(0, O, (T, N)), jnp.int32),
        action=jnp.asarray(r.normal(size=(T, N, A)), jnp.float32), log_prob=jnp.full((T, N), -2.0),
        reward=jnp.ones((T, N)), terminated=jnp.zeros((T, N), bool), truncated=jnp.zeros((T, N), bool),
        next_obs=jnp.asarray(r.normal(size=(T, N, D)), jnp.float32), next_q=jnp.zeros((T, N, O)),
        next_beta=jnp.full((T, N, O), 0.5), option_terminated=jnp.zeros((T, N), bool))
    p, s, m = jax.jit(lambda p, s, t: update(nets, p, s, t, hp, jax.random.PRNGKey(0), 3, 4))(
        params, opt_state, tr)
    assert int(s["critic"][1][0].count) == 3 * 4  # K epochs x M minibatches critic steps
    assert all(np.isfinite(float(v)) for v in m.values())


def per_leaf_step(nets, params, opt_state, mb, hp):
    """Reference for the flat update: the optimizer on parameter trees, leaf by leaf (optax as
    documented), with the per-option vmap and the starved-option gating."""
    grads, metrics = jax.grad(losses.option_critic_loss, has_aux=True)(params, nets, mb, hp)
    counts = {"policy": metrics.pop("counts"), "termination": metrics.pop("term_counts")}
    tx = make_optimizer(hp)
    new_p, new_s = {}, {}
    for k in params:
        if k in counts:
            upd, st = jax.vmap(tx.update)(grads[k], opt_state[k], params[k])
            has = counts[k] > 0
            sel = lambda n, o: jax.tree.map(  # noqa: E731
                lambda a, b: jnp.where(has.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), n, o)
            new_p[k], new_s[k] = sel(optax.apply_updates(params[k], upd), params[k]), sel(st, opt_state[k])
        else:
            upd, new_s[k] = tx.update(grads[k], opt_state[k], params[k])
            new_p[k] = optax.apply_updates(params[k], upd)
    return new_p, new_s, metrics


def test_flat_update_equals_per_leaf_optimizer_over_epochs_and_minibatches():
    """`update` keeps parameters and Adam moments flat through its K x M scan and sums the metrics
    in the carry; the same permutations stepped through the per-leaf optimizer agree with it."""
    hp, nets, params, opt_state, _ = setup()
    r = np.random.default_rng(9)
    T, N, K, M = 8, 4, 2, 4
    tr = Transition(
        obs=jnp.asarray(r.normal(size=(T, N, D)), jnp.float32),
        option=jnp.asarray(r.integers(0, O, (T, N)), jnp.int32),
        action=jnp.asarray(r.normal(size=(T, N, A)), jnp.float32), log_prob=jnp.full((T, N), -2.0),
        reward=jnp.asarray(r.normal(size=(T, N)), jnp.float32),
        terminated=jnp.asarray(r.random((T, N)) < 0.1), truncated=jnp.zeros((T, N), bool),
        next_obs=jnp.asarray(r.normal(size=(T, N, D)), jnp.float32),
        next_q=jnp.asarray(r.normal(size=(T, N, O)), jnp.float32),
        next_beta=jnp.asarray(r.random((T, N, O)), jnp.float32),
        option_terminated=jnp.asarray(r.random((T, N)) < 0.3))
    rng = jax.random.PRNGKey(3)
    p_flat, s_flat, m_flat = jax.jit(lambda p, s, t: update(nets, p, s, t, hp, rng, K, M))(
        params, opt_state, tr)

    data = prepare(nets, params, tr, hp)
    step = jax.jit(lambda p, s, mb: per_leaf_step(nets, p, s, mb, hp))
    p, s, seen = params, opt_state, []
    for key in jax.random.split(rng, K):
        perm = jax.random.permutation(key, T * N)
        for j in range(M):
            idx = perm.reshape(M, -1)[j]
            p, s, m = step(p, s, jax.tree.map(lambda x: x[idx], data))
            seen.append(m)
    assert_trees_close(p_flat, p, rtol=1e-5, atol=1e-6)
    assert_trees_close(s_flat, s, rtol=1e-5, atol=1e-6)
    for name in seen[0]:
        np.testing.assert_allclose(float(m_flat[name]), np.mean([float(m[name]) for m in seen]),
                                   rtol=1e-5, atol=1e-6)
    assert int(s_flat["critic"][1][0].count) == K * M
