"""The collapse remedies and diagnostics against tiny numpy references.

Each remedy is a config switch that must change the loss exactly as its equation says (and nothing
when off): DEOC's diversity reward (`diversity_coef`), interest functions (`interest`), the
entropy floor on the policy over options (`option_ent_floor`). The diagnostics
(`analysis.option_diagnostics`, `learner.advantage_diagnostics`) are checked the same way.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oc_jax.core import analysis, config, learner, losses, selection
from oc_jax.core.networks import make_networks

rng = np.random.default_rng(3)


# --- numpy references ----------------------------------------------------------------------------
def np_kl(mp, lsp, mq, lsq):
    sp, sq = np.exp(lsp), np.exp(lsq)
    return np.sum(np.log(sq / sp) + (sp**2 + (mp - mq) ** 2) / (2 * sq**2) - 0.5, axis=-1)


def np_diversity(mean, log_std, active):
    b, o, _ = mean.shape
    out = np.zeros(b)
    pairs = [(i, j) for i in range(o) for j in range(o) if i != j and active[i] and active[j]]
    for i, j in pairs:
        out += np_kl(mean[:, i], log_std[i], mean[:, j], log_std[j])
    return out / len(pairs) if pairs else out


def np_softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def np_eps_greedy(q, eps, active):
    k = active.sum()
    p = np.where(active, eps / k, 0.0) * np.ones_like(q)
    qa = np.where(active, q, -np.inf)
    p[np.arange(len(q)), qa.argmax(-1)] += 1 - eps
    return p


# --- DEOC: diversity reward ----------------------------------------------------------------------
@pytest.mark.parametrize("active", [None, np.array([True, True, False, True])])
def test_option_diversity_matches_numpy_pairwise_kl(active):
    mean = rng.normal(size=(16, 4, 3)).astype(np.float32)
    log_std = rng.normal(scale=0.3, size=(4, 3)).astype(np.float32)
    got = losses.option_diversity(jnp.asarray(mean), jnp.asarray(log_std),
                                  None if active is None else jnp.asarray(active))
    ref = np_diversity(mean, log_std, np.ones(4, bool) if active is None else active)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 4), st.integers(1, 3), st.integers(0, 10_000))
def test_diversity_is_nonnegative_and_zero_for_identical_options(o, a, seed):
    r = np.random.default_rng(seed)
    mean = r.normal(size=(5, o, a)).astype(np.float32)
    log_std = r.normal(scale=0.5, size=(o, a)).astype(np.float32)
    d = np.asarray(losses.option_diversity(jnp.asarray(mean), jnp.asarray(log_std)))
    assert np.all(d >= -1e-5)
    same = np.repeat(mean[:, :1], o, axis=1)
    d0 = losses.option_diversity(jnp.asarray(same), jnp.asarray(np.repeat(log_std[:1], o, 0)))
    np.testing.assert_allclose(d0, 0.0, atol=1e-6)  # one option, or identical ones: no pairs differ


def test_diversity_reward_equation_and_off_is_bit_identical():
    r = rng.normal(size=32).astype(np.float32)
    d = np.abs(rng.normal(size=32)).astype(np.float32)
    tau = 0.3
    np.testing.assert_allclose(losses.diversity_reward(r, d, jnp.float32(tau)), (1 - tau) * r + tau * d,
                               rtol=1e-6)
    off = np.asarray(losses.diversity_reward(jnp.asarray(r), jnp.asarray(d), jnp.float32(0.0)))
    assert off.tobytes() == r.tobytes()


def _batch(nets, params, t=6, n=3, d=3, a=2, o=2):
    from oc_jax.core.rollout import Transition

    obs = rng.normal(size=(t, n, d)).astype(np.float32)
    nxt = rng.normal(size=(t, n, d)).astype(np.float32)
    option = rng.integers(0, o, size=(t, n)).astype(np.int32)
    return Transition(
        obs=jnp.asarray(obs), option=jnp.asarray(option),
        action=jnp.asarray(rng.normal(size=(t, n, a)).astype(np.float32)),
        log_prob=jnp.zeros((t, n)), reward=jnp.asarray(rng.normal(size=(t, n)).astype(np.float32)),
        terminated=jnp.asarray(rng.random((t, n)) < 0.2), truncated=jnp.zeros((t, n), bool),
        next_obs=jnp.asarray(nxt), next_q=nets.q(params, jnp.asarray(nxt)),
        next_beta=nets.beta(params, jnp.asarray(nxt)),
        option_terminated=jnp.asarray(rng.random((t, n)) < 0.3))


def test_prepare_uses_the_deoc_reward_in_the_one_step_target():
    nets = make_networks(2, 2, (8,))
    params = nets.init(jax.random.PRNGKey(1), 3)
    batch = _batch(nets, params)
    tau, gamma, c = 0.25, 0.9, 0.05
    hp = config.Config(diversity_coef=tau, gamma=gamma, deliberation_cost=c).hparams()
    data = learner.prepare(nets, params, batch, hp)
    mean, log_std = (np.asarray(x) for x in nets.pi(params, batch.obs))
    div = np_diversity(mean.reshape(-1, 2, 2), log_std, np.ones(2, bool)).reshape(6, 3)
    nq, nb = np.asarray(batch.next_q), np.asarray(batch.next_beta)
    w = np.asarray(batch.option)
    beta = np.take_along_axis(nb, w[..., None], -1)[..., 0]
    u = (1 - beta) * np.take_along_axis(nq, w[..., None], -1)[..., 0] + beta * nq.max(-1)
    r_t = (1 - tau) * np.asarray(batch.reward) + tau * div - c * np.asarray(batch.option_terminated)
    ref = r_t + gamma * (1 - np.asarray(batch.terminated)) * u
    np.testing.assert_allclose(data.target, ref.reshape(-1), rtol=1e-5, atol=1e-5)
    off = learner.prepare(nets, params, batch, hp.replace(diversity_coef=jnp.float32(0.0)))
    ref_off = (np.asarray(batch.reward) - c * np.asarray(batch.option_terminated)
               + gamma * (1 - np.asarray(batch.terminated)) * u)
    np.testing.assert_allclose(off.target, ref_off.reshape(-1), rtol=1e-5, atol=1e-5)


# --- interest functions --------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["epsilon_greedy", "softmax"])
@pytest.mark.parametrize("padded", [False, True])
def test_interest_reweights_the_policy_over_options(policy, padded):
    o = 3
    nets = make_networks(o, 2, (8,), option_policy=policy, interest=True, padded=padded)
    params = nets.init(jax.random.PRNGKey(2), 4)
    # a non-trivial interest: scale the output layer up so I_w(s) spreads over (0, 1)
    params["interest"] = jax.tree.map(lambda x: 300.0 * x, params["interest"])
    obs = jnp.asarray(rng.normal(size=(10, 4)).astype(np.float32))
    q = jnp.asarray(rng.normal(size=(10, o)).astype(np.float32))
    active = np.array([True, True, False]) if padded else np.ones(o, bool)
    act = jnp.asarray(active) if padded else None
    eps = 0.2
    got = np.asarray(selection.option_probs(nets, params, obs, q, jnp.float32(eps), act))
    interest = 1 / (1 + np.exp(-np.asarray(nets.interest_logits(params, obs), np.float64)))
    assert interest.min() < 0.2 and interest.max() > 0.8
    base = (np_eps_greedy(np.asarray(q, np.float64), eps, active) if policy == "epsilon_greedy"
            else np_softmax(np.where(active, np.asarray(nets.option_logits(params, obs), np.float64),
                                     -np.inf)))
    ref = interest * base * active
    ref = ref / ref.sum(-1, keepdims=True)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-6)
    # the bootstrap is the expectation under pi_I
    v = losses.bootstrap_value(nets, params, obs, q, act, jnp.float32(eps))
    np.testing.assert_allclose(v, (ref * np.asarray(q)).sum(-1), rtol=1e-4, atol=1e-5)


def test_interest_gradient_matches_the_analytic_form():
    """d/dz_j of -w sum_w' pi_I(w'|s') Q(s', w') = -w pi_I,j (1 - I_j) (Q_j - V_I): the interest
    gradient of Khetarpal et al. (2020, Theorem 1) with the epsilon-greedy base held fixed."""
    b, o = 7, 3
    q = rng.normal(size=(b, o)).astype(np.float32)
    z = rng.normal(size=(b, o)).astype(np.float32)
    w = rng.random(b).astype(np.float32)
    base = np_eps_greedy(q.astype(np.float64), 0.3, np.ones(o, bool))

    def loss(z):
        logits = jnp.log(jnp.asarray(base, jnp.float32)) + jax.nn.log_sigmoid(z)
        return losses.option_policy_loss(logits, jnp.asarray(q), jnp.asarray(w), 0.0)[0].sum()

    got = jax.grad(loss)(jnp.asarray(z))
    i = 1 / (1 + np.exp(-z.astype(np.float64)))
    p = base * i / (base * i).sum(-1, keepdims=True)
    v = (p * q).sum(-1, keepdims=True)
    ref = -w[:, None] * p * (1 - i) * (q - v)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-6)


def test_interest_params_get_gradient_and_plain_nets_have_none():
    for interest in (False, True):
        nets = make_networks(2, 2, (8,), interest=interest)
        params = nets.init(jax.random.PRNGKey(0), 3)
        assert ("interest" in params) == interest
    nets = make_networks(2, 2, (8,), interest=True)
    params = nets.init(jax.random.PRNGKey(0), 3)
    batch = _batch(nets, params)
    hp = config.Config(interest=True).hparams()
    mb = learner.prepare(nets, params, batch, hp)
    grads = jax.grad(lambda p: losses.option_critic_loss(p, nets, mb, hp)[0])(params)
    assert any(float(jnp.abs(g).max()) > 0 for g in jax.tree.leaves(grads["interest"]))


# --- entropy floor -------------------------------------------------------------------------------
def test_entropy_floor_hinge_matches_numpy():
    h = np.abs(rng.normal(size=50)).astype(np.float32)
    got = losses.entropy_floor_loss(jnp.asarray(h), jnp.float32(0.6), jnp.float32(2.0))
    np.testing.assert_allclose(got, 2.0 * np.maximum(0.6 - h, 0.0), rtol=1e-6)
    np.testing.assert_array_equal(losses.entropy_floor_loss(jnp.asarray(h), jnp.float32(0.0),
                                                            jnp.float32(2.0)), 0.0)


def test_entropy_floor_adds_its_hinge_to_the_option_critic_loss():
    nets = make_networks(2, 2, (8,), option_policy="softmax")
    params = nets.init(jax.random.PRNGKey(4), 3)
    params["selector"] = jax.tree.map(lambda x: 200.0 * x, params["selector"])  # peaked pi_Omega
    batch = _batch(nets, params)
    base = config.Config(option_policy="softmax")
    mb = learner.prepare(nets, params, batch, base.hparams())
    off, _ = losses.option_critic_loss(params, nets, mb, base.hparams())
    floor, coef = 0.5, 3.0
    hp = base.replace(option_ent_floor=floor, option_ent_floor_coef=coef).hparams()
    on, m = losses.option_critic_loss(params, nets, mb, hp)
    p = np_softmax(np.asarray(nets.option_logits(params, mb.next_obs), np.float64))
    h = -(p * np.log(p)).sum(-1)
    live = 1 - np.asarray(mb.terminated)
    ref = np.mean(coef * np.maximum(floor - h, 0.0) * live)
    assert ref > 0.01  # the peaked policy is below the floor somewhere
    np.testing.assert_allclose(float(on - off), ref, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(float(m["loss/option_entropy_floor"]), ref, rtol=1e-3, atol=1e-6)


# --- diagnostics ---------------------------------------------------------------------------------
def test_option_diagnostics_match_numpy():
    t, n, o = 40, 3, 3
    option = rng.integers(0, o, size=(t, n))
    next_option = rng.integers(0, o, size=(t, n))
    done = rng.random((t, n)) < 0.1
    term = (rng.random((t, n)) < 0.4) & ~done
    q = rng.normal(size=(t, n, o)).astype(np.float32)
    beta = rng.random((t, n, o)).astype(np.float32)
    probs = np_softmax(rng.normal(size=(t, n, o))).astype(np.float32)
    got = jax.jit(analysis.option_diagnostics, static_argnums=7)(
        option, next_option, term, done, q, beta, probs, o)
    live = ~done
    v = (probs * q).sum(-1)
    edges = np.quantile(v[live], [1 / 3, 2 / 3])
    region = np.searchsorted(edges, v, side="right")
    np.testing.assert_allclose(got["diag/region_edges"], edges, rtol=1e-5)
    for r in range(3):
        m = live & (region == r)
        np.testing.assert_allclose(got["diag/beta_by_region"][:, r], beta[m].mean(0), rtol=1e-5)
        np.testing.assert_allclose(got["diag/usage_by_region"][:, r],
                                   np.bincount(option[m], minlength=o) / m.sum(), rtol=1e-5)
    greedy = q.argmax(-1)
    np.testing.assert_allclose(got["diag/nongreedy_rate"], (next_option != greedy)[term].mean(), rtol=1e-6)
    s = np.sort(q, -1)
    np.testing.assert_allclose(got["diag/q_gap"], (s[..., -1] - s[..., -2])[live].mean(), rtol=1e-5)
    np.testing.assert_allclose(got["diag/q_by_option"], q[live].mean(0), rtol=1e-5, atol=1e-6)
    # a shorter next_option trace ([T - 1]) skips the last step's re-choice
    short = analysis.option_diagnostics(option, next_option[:-1], term, done, q, beta, probs, o)
    np.testing.assert_allclose(short["diag/nongreedy_rate"],
                               (next_option != greedy)[:-1][term[:-1]].mean(), rtol=1e-6)


def test_option_diagnostics_padded_and_one_option():
    t, n = 12, 2
    q = rng.normal(size=(t, n, 3)).astype(np.float32)
    probs = np.full((t, n, 3), 1 / 3, np.float32)
    z = np.zeros((t, n), bool)
    opt = np.zeros((t, n), np.int32)
    got = analysis.option_diagnostics(opt, opt, z, z, q, np.ones((t, n, 3), np.float32), probs, 3,
                                      jnp.asarray([True, False, False]))
    assert np.isnan(float(got["diag/q_gap"]))  # one active option: no gap
    assert np.isnan(np.asarray(got["diag/q_by_option"])[1:]).all()


def test_advantage_diagnostics_match_numpy():
    b, o = 60, 3
    opt = rng.integers(0, 2, size=b).astype(np.int32)  # option 2 gets no samples
    adv = rng.normal(size=b).astype(np.float32) * (1 + opt)
    term_adv = rng.normal(size=b).astype(np.float32)
    terminated = rng.random(b) < 0.2
    z = jnp.zeros(b)
    data = losses.LossInputs(obs=z, next_obs=z, option=jnp.asarray(opt), action=z, log_prob=z,
                             terminated=jnp.asarray(terminated), advantage=jnp.asarray(adv), target=z,
                             q_old=z, termination_advantage=jnp.asarray(term_adv), next_q=z,
                             next_beta=z)
    got = learner.advantage_diagnostics(data, o)
    for w in range(2):
        a = adv[opt == w]
        np.testing.assert_allclose(got["diag/adv_mean_by_option"][w], a.mean(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got["diag/adv_abs_by_option"][w], np.abs(a).mean(), rtol=1e-5)
        np.testing.assert_allclose(got["diag/adv_std_by_option"][w], a.std(), rtol=1e-4)
        np.testing.assert_allclose(got["diag/term_adv_by_option"][w],
                                   term_adv[(opt == w) & ~terminated].mean(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got["diag/sample_share_by_option"][w], (opt == w).mean(), rtol=1e-6)
    assert np.isnan(float(got["diag/adv_std_by_option"][2]))
    assert float(got["diag/sample_share_by_option"][2]) == 0.0


def test_diagnostics_switch_logs_diag_keys_and_off_logs_none():
    from oc_jax.core.train import make_train

    small = dict(total_steps=256, horizon=128, num_envs=2, num_minibatches=2, update_epochs=1,
                 hidden_sizes=(8,), env="probe_counter", num_options=2, max_options=3)
    keys = {}
    for on in (False, True):
        cfg = config.Config(**small, diagnostics=on, interest=on, diversity_coef=0.1 if on else 0.0)
        tr = make_train(cfg)
        _, m = jax.eval_shape(tr.train, jax.random.PRNGKey(0), cfg.hparams())  # keys, shapes
        keys[on] = {k for k in m if k.startswith("diag/")}
        if on:
            assert m["diag/beta_by_region"].shape == (2, 3, analysis.NUM_REGIONS)
            assert set(keys[on]) - set(analysis.PER_OPTION_KEYS) == {
                "diag/region_edges", "diag/nongreedy_rate", "diag/q_gap"}
    assert not keys[False] and keys[True]


def test_new_fields_kinds_and_validation():
    kinds = config.FIELD_KINDS
    assert kinds["diversity_coef"] == kinds["option_ent_floor"] == kinds["option_ent_floor_coef"] == "traced"
    assert kinds["interest"] == kinds["diagnostics"] == "static"
    for bad in (dict(diversity_coef=1.5), dict(option_ent_floor=-1.0), dict(interest="yes?"),
                dict(algo="ppo", num_options=1, interest=True)):
        with pytest.raises(config.ConfigError):
            config.from_dict(bad)


def test_ranked_diagnostics_puts_the_most_used_option_first_and_plots(tmp_path):
    from oc_jax.report.plots import plot_diagnostics, ranked_diagnostics

    rows = []
    for seed, major in ((0, 1), (1, 0)):  # seed 0's most used option is option 1
        for i in range(10):
            share = [0.2, 0.8] if major == 1 else [0.7, 0.3]
            rows.append({"seed": seed, "env_steps": 1000 * (i + 1),
                         "diag/sample_share_by_option": share,
                         "diag/adv_abs_by_option": [share[0] * 10, share[1] * 10],
                         "diag/adv_std_by_option": [1.0, 2.0], "diag/term_adv_by_option": [0.1, -0.1],
                         "diag/beta_by_region": [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
                         "diag/usage_by_region": [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]],
                         "diag/q_by_option": [1.0, 2.0], "diag/nongreedy_rate": 0.1, "diag/q_gap": 0.5})
    d = ranked_diagnostics(rows, 2)
    np.testing.assert_array_equal(d["rank"], [[1, 0], [0, 1]])
    np.testing.assert_allclose(d["diag/sample_share_by_option"][:, 0, 0], [0.8, 0.7])
    np.testing.assert_allclose(d["diag/beta_by_region"][0, 0, 0], [0.4, 0.5, 0.6])  # option 1 first
    np.testing.assert_allclose(d["diag/beta_by_region"][1, 0, 0], [0.1, 0.2, 0.3])
    assert plot_diagnostics(rows, 2, tmp_path / "d.png").stat().st_size > 1000
