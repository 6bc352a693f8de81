"""Issue-4 switches: lambda-returns / GAE, value clipping, softmax policy over options, normalisers,
and PPO as the one-option agent (same loss and update code)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_jax.core import losses
from oc_jax.core.config import Config, ConfigError
from oc_jax.core.learner import FlatGroups, apply_flat_gradients, init_opt_state
from oc_jax.core.networks import make_networks
from oc_jax.core.normalize import init_norm, normalize_obs, scale_reward, update_obs
from oc_jax.core.train import lr_schedule, make_train

rng = np.random.default_rng(0)
T, N, O = 12, 3, 2


def np_gae(reward, value, next_value, terminated, truncated, gamma, lam):
    """Textbook GAE(lambda) with terminal / truncation masks, one env, loops only."""
    adv = np.zeros_like(reward)
    last = 0.0
    for t in reversed(range(len(reward))):
        done = terminated[t] or truncated[t] or t == len(reward) - 1
        delta = reward[t] + gamma * (0.0 if terminated[t] else next_value[t]) - value[t]
        last = delta + (0.0 if done else gamma * lam * last)
        adv[t] = last
    return adv


def test_lambda_returns_with_one_option_are_gae_with_termination_and_truncation_masks():
    reward = rng.normal(size=(T, N)).astype(np.float32)
    v = rng.normal(size=(T + 1, N)).astype(np.float32)  # V(s_0..s_T) along one chain per env
    terminated = np.zeros((T, N), bool)
    truncated = np.zeros((T, N), bool)
    terminated[3, 0], truncated[7, 1], terminated[T - 1, 2] = True, True, True
    next_v = v[1:].copy()
    next_v[7, 1] = 5.0  # the true s_{t+1} of a truncation differs from the next sample's state
    gamma, lam = 0.9, 0.8
    g = losses.lambda_returns(jnp.asarray(reward), jnp.asarray(terminated),
                              jnp.asarray(terminated | truncated), jnp.asarray(next_v), gamma, lam)
    for n in range(N):
        ref = np_gae(reward[:, n], v[:-1, n], next_v[:, n], terminated[:, n], truncated[:, n],
                     gamma, lam)
        np.testing.assert_allclose(np.asarray(g)[:, n] - v[:-1, n], ref, rtol=1e-5, atol=1e-5)


def np_option_lambda_returns(r_hat, terminated, done, u, gamma, lam):
    g = np.zeros_like(r_hat)
    for t in reversed(range(len(r_hat))):
        follow = u[t] if (done[t] or t == len(r_hat) - 1) else g[t + 1]
        g[t] = r_hat[t] + (0.0 if terminated[t] else gamma * ((1 - lam) * u[t] + lam * follow))
    return g


def test_option_lambda_returns_match_numpy_and_lambda_zero_is_the_one_step_q_u():
    reward = rng.normal(size=(T, N)).astype(np.float32)
    opt_term = rng.random((T, N)) < 0.3
    terminated = rng.random((T, N)) < 0.1
    done = terminated | (rng.random((T, N)) < 0.1)
    next_q = rng.normal(size=(T, N, O)).astype(np.float32)
    next_beta = rng.random((T, N, O)).astype(np.float32)
    option = rng.integers(0, O, (T, N))
    gamma, c = 0.95, 0.1
    v_star = next_q.max(-1)
    u = np.asarray(losses.continuation(jnp.asarray(next_q), jnp.asarray(next_beta),
                                       jnp.asarray(option), jnp.asarray(v_star)))
    r_hat = np.asarray(losses.reward_hat(jnp.asarray(reward), jnp.asarray(opt_term), c))
    for lam in (0.0, 0.7, 1.0):
        g = losses.lambda_returns(jnp.asarray(r_hat), jnp.asarray(terminated), jnp.asarray(done),
                                  jnp.asarray(u), gamma, lam)
        for n in range(N):
            ref = np_option_lambda_returns(r_hat[:, n], terminated[:, n], done[:, n], u[:, n],
                                           gamma, lam)
            np.testing.assert_allclose(np.asarray(g)[:, n], ref, rtol=1e-5, atol=1e-5)
    one_step = losses.q_u_target(*(jnp.asarray(x).reshape((-1,) + x.shape[2:]) for x in (
        reward, terminated, opt_term, next_q, next_beta, option)), gamma, c)
    g0 = losses.lambda_returns(jnp.asarray(r_hat), jnp.asarray(terminated), jnp.asarray(done),
                               jnp.asarray(u), gamma, 0.0)
    np.testing.assert_allclose(np.asarray(g0).reshape(-1), one_step, rtol=1e-6, atol=1e-6)


def test_clipped_value_loss_matches_numpy_and_switch_off_is_plain_squared_error():
    q, q_old, g = (rng.normal(size=64).astype(np.float32) for _ in range(3))
    eps = 0.2
    ref = np.maximum((q - g) ** 2, (q_old + np.clip(q - q_old, -eps, eps) - g) ** 2)
    np.testing.assert_allclose(losses.critic_loss(q, g, q_old, eps, 1.0), ref, rtol=1e-5)
    np.testing.assert_allclose(losses.critic_loss(q, g, q_old, eps, 0.0), (q - g) ** 2, rtol=1e-5)


def test_standardize_switch():
    x = jnp.asarray(rng.normal(3.0, 2.0, size=256), jnp.float32)
    z = losses.standardize(x, 1.0)
    np.testing.assert_allclose([float(z.mean()), float(z.std())], [0.0, 1.0], atol=1e-4)
    np.testing.assert_array_equal(losses.standardize(x, 0.0), x)


def test_softmax_option_policy_gradient_raises_the_better_option_and_entropy_term():
    logits = jnp.zeros((1, 3))
    q = jnp.asarray([[0.0, 1.0, -1.0]])
    w = jnp.ones(1)
    grad = jax.grad(lambda lg: losses.option_policy_loss(lg, q, w, 0.0)[0].sum())(logits)[0]
    assert grad[1] < 0 < grad[2]  # descent raises the logit of the best option, lowers the worst
    # entropy term: gradient at uniform is 0 (max entropy); on a peaked policy it pushes back
    peaked = jnp.asarray([[3.0, 0.0, 0.0]])
    g_ent = jax.grad(lambda lg: losses.option_policy_loss(lg, q * 0, w, 1.0)[0].sum())(peaked)[0]
    assert g_ent[0] > 0
    loss, ent = losses.option_policy_loss(logits, q, w, 0.5)
    np.testing.assert_allclose(ent, np.log(3), rtol=1e-6)
    np.testing.assert_allclose(loss, -(0.0 + 0.5 * np.log(3)), rtol=1e-6)  # -(E_pi Q + c H)
    zero = jax.grad(lambda lg: losses.option_policy_loss(lg, q, w * 0, 0.5)[0].sum())(logits)
    np.testing.assert_array_equal(zero, 0.0)  # weight beta = 0: no decision, no gradient


def test_obs_normaliser_matches_numpy_running_mean_and_var():
    norm = init_norm(3, 5)
    batches = [rng.normal([1.0, -2.0, 5.0], [0.5, 2.0, 3.0], size=(5, 3)).astype(np.float32)
               for _ in range(7)]
    for b in batches:
        norm = update_obs(norm, jnp.asarray(b))
    seen = np.concatenate(batches)
    np.testing.assert_allclose(norm.obs.mean, seen.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.obs.std, seen.std(0), rtol=1e-4)
    hp_on = Config(normalize_obs=True).hparams()
    x = jnp.asarray(batches[0])
    np.testing.assert_allclose(normalize_obs(norm, x, hp_on), np.clip(
        (batches[0] - seen.mean(0)) / seen.std(0), -10, 10), rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(normalize_obs(norm, x, Config().hparams()), x)


def test_reward_scaling_divides_by_running_std_of_discounted_return():
    hp = Config(normalize_reward=True, gamma=0.9).hparams()
    norm = init_norm(1, 2)
    rewards = rng.normal(1.0, 1.0, size=(20, 2)).astype(np.float32)
    done = np.zeros((20, 2), bool)
    done[9, 0] = True
    ret, rets = np.zeros(2), []
    for t in range(20):
        norm, scaled = scale_reward(norm, jnp.asarray(rewards[t]), jnp.asarray(done[t]), hp)
        ret = ret * 0.9 + rewards[t]
        rets.append(ret.copy())
        std = np.concatenate(rets).std()
        np.testing.assert_allclose(scaled, np.clip(rewards[t] / np.sqrt(std**2 + 1e-8), -10, 10),
                                   rtol=1e-4)
        ret = np.where(done[t], 0.0, ret)


PROBE = dict(env="probe_constant", num_envs=4, horizon=32, num_minibatches=2, update_epochs=2,
             hidden_sizes=(8,), total_steps=64, iters_per_chunk=2, advantage="gae",
             normalize_obs=True, normalize_advantage=True, clip_value_loss=True)


def test_ppo_is_the_one_option_agent_same_policy_and_critic_updates():
    """algo: ppo differs from a 1-option option agent only by having no termination network: the
    shared loss/update code gives identical policy and critic parameters."""
    key = jax.random.PRNGKey(0)
    runs = {}
    for algo in ("ppo", "oc"):
        cfg = Config(**PROBE, algo=algo, num_options=1, eta=0.0)
        tr = make_train(cfg)
        runs[algo] = jax.jit(tr.train)(key, cfg.hparams())
    (s_ppo, m_ppo), (s_oc, m_oc) = runs["ppo"], runs["oc"]
    assert "termination" not in s_ppo.params and "termination" in s_oc.params
    for group in ("policy", "critic"):
        for a, b in zip(jax.tree.leaves(s_ppo.params[group]), jax.tree.leaves(s_oc.params[group])):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(m_ppo["loss/critic"], m_oc["loss/critic"], rtol=1e-6)


def test_softmax_option_policy_trains_and_changes_its_selector():
    cfg = Config(**PROBE, num_options=2, option_policy="softmax", option_ent_coef=0.01, lr=1e-2)
    tr = make_train(cfg)
    key = jax.random.PRNGKey(1)
    state0 = jax.jit(tr.init)(key, cfg.hparams())
    state, metrics = jax.jit(tr.train)(key, cfg.hparams())
    assert np.isfinite(np.asarray(metrics["loss/option_policy"])).all()
    moved = [float(jnp.abs(a - b).max()) for a, b in zip(
        jax.tree.leaves(state.params["selector"]), jax.tree.leaves(state0.params["selector"]))]
    assert max(moved) > 0


@pytest.mark.parametrize("kw, field", [
    (dict(algo="ppo", num_options=2), "num_options"),
    (dict(algo="ppo", num_options=1, option_policy="softmax"), "option_policy"),
    (dict(algo="a2c"), "algo"), (dict(advantage="td"), "advantage"),
    (dict(option_policy="greedy"), "option_policy"),
    (dict(global_grad_clip="yes"), "global_grad_clip"),
    (dict(gae_lambda=1.5), "gae_lambda"), (dict(normalize_obs=1), "normalize_obs"),
    (dict(vf_coef=-1.0), "vf_coef"), (dict(option_ent_coef=float("inf")), "option_ent_coef"),
])
def test_new_fields_are_validated(kw, field):
    with pytest.raises(ConfigError, match=f"'{field}'"):
        Config(**kw)


def test_global_grad_clip_scales_all_gradients_by_one_norm_and_anneal_schedule():
    import optax

    nets = make_networks(2, 1, (4,))
    params = nets.init(jax.random.PRNGKey(0), 3)
    grads = jax.tree.map(lambda p: jnp.full_like(p, 0.3), params)
    counts = {"policy": jnp.ones(2), "termination": jnp.ones(2)}
    cfg = Config(global_grad_clip=True, max_grad_norm=0.5, lr=0.1)
    hp = cfg.hparams()
    fg = FlatGroups.of(params)
    flat, _ = apply_flat_gradients(fg.flat(params), fg.flat_state(init_opt_state(params, hp)),
                                   fg.flat(grads), hp, counts, 0.5)
    got = fg.tree(flat)
    g = optax.tree.norm(grads)
    scaled = jax.tree.map(lambda x: x * 0.5 / g, grads)
    adam = optax.adam(0.05, eps=1e-5)  # lr 0.1 x lr_scale 0.5, no per-network clip
    for k in params:
        upd_fn = jax.vmap(adam.update) if k in ("policy", "termination") else adam.update
        init_fn = jax.vmap(adam.init) if k in ("policy", "termination") else adam.init
        upd, _ = upd_fn(scaled[k], init_fn(params[k]), params[k])
        for a, b in zip(jax.tree.leaves(got[k]), jax.tree.leaves(optax.apply_updates(params[k], upd))):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    on = Config(anneal_lr=True, total_steps=4096, horizon=1024, num_envs=8, num_minibatches=8)
    np.testing.assert_allclose([float(lr_schedule(on, on.hparams(), i)) for i in range(4)],
                               [1.0, 0.75, 0.5, 0.25])
    assert float(lr_schedule(on, Config().hparams(), 3)) == 1.0


def test_intra_option_entropy_bonus_matches_reference():
    """total(ent_coef=c) = total(0) - c * sum_w mean_{samples of w} H(pi_w), H = sum(log_std) + const."""
    nets = make_networks(2, 2, (4,))
    params = nets.init(jax.random.PRNGKey(0), 3)
    params["policy"]["params"]["log_std"] = jnp.asarray([[0.1, -0.3], [0.5, 0.2]])
    r = np.random.default_rng(1)
    B = 16
    mb = losses.LossInputs(
        obs=jnp.asarray(r.normal(size=(B, 3)), jnp.float32),
        next_obs=jnp.asarray(r.normal(size=(B, 3)), jnp.float32),
        option=jnp.asarray(r.integers(0, 2, B), jnp.int32),
        action=jnp.asarray(r.normal(size=(B, 2)), jnp.float32),
        log_prob=jnp.zeros(B), terminated=jnp.zeros(B, bool), advantage=jnp.ones(B),
        target=jnp.zeros(B), q_old=jnp.zeros(B), termination_advantage=jnp.zeros(B),
        next_q=jnp.zeros((B, 2)), next_beta=jnp.zeros(B))
    c = 0.3
    t0, _ = losses.option_critic_loss(params, nets, mb, Config(ent_coef=0.0).hparams())
    t1, _ = losses.option_critic_loss(params, nets, mb, Config(ent_coef=c).hparams())
    h = np.asarray(params["policy"]["params"]["log_std"]).sum(-1) + np.log(2 * np.pi * np.e)
    ref = -c * h.sum()  # per-option mean of a per-option constant; both options present
    assert set(np.asarray(mb.option)) == {0, 1}
    np.testing.assert_allclose(float(t1 - t0), ref, rtol=1e-5)


def test_frozen_normaliser_rollout_keeps_the_statistics_and_the_rest_of_the_step():
    """rollout(learn_stats=False) (evaluation) leaves the normaliser statistics exactly as given and
    otherwise takes the same step as the training rollout: same actions at the first step (the
    observation there is normalised before any update)."""
    from oc_jax.core.rollout import rollout

    cfg = Config(**{**PROBE, "normalize_reward": True})
    tr = make_train(cfg)
    hp = cfg.hparams()
    state = jax.jit(tr.init)(jax.random.PRNGKey(0), hp)
    key = jax.random.PRNGKey(1)
    run = jax.jit(lambda a, k, learn: rollout(tr.env, tr.nets, state.params, hp, a, k, 4, learn),
                  static_argnums=2)
    learned, t_learn, _ = run(state.actor, key, True)
    frozen, t_frozen, _ = run(state.actor, key, False)
    for a, b in zip(jax.tree.leaves(frozen.norm), jax.tree.leaves(state.actor.norm)):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in
               zip(jax.tree.leaves(learned.norm.obs), jax.tree.leaves(state.actor.norm.obs)))
    np.testing.assert_array_equal(t_frozen.action[0], t_learn.action[0])
