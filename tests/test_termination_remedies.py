"""The termination remedies against tiny numpy references (docs/algorithm.md, "Collapse remedies").

Three switches act on the collapse mechanism of docs/options.md (the dominant option's beta
falling to ~0.01 under eta and its value lead): a floor on the termination probability
(`beta_floor`, `selection.floored_beta`), a rate prior on each option's mean beta toward a target
duration (`beta_target_duration`, `losses.termination_rate_prior`) and eta annealed to 0
(`anneal_eta`, `train.eta_schedule`). Each must change what its equation says, and nothing when off.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oc_jax.core import config, learner, losses, selection, train
from oc_jax.core.networks import make_networks

rng = np.random.default_rng(38)


# --- numpy references ----------------------------------------------------------------------------
def np_bernoulli_kl(p, q, eps=1e-6):
    # q = 1/D clipped as float32 holds it (D = 1: 1 - 1e-6 rounds to 1 - 1.013e-6 there)
    q = np.float64(np.clip(np.float32(q), np.float32(eps), np.float32(1 - eps)))
    p = np.clip(p, eps, 1 - eps)
    return p * np.log(p / q) + (1 - p) * np.log((1 - p) / (1 - q))


def np_rate_prior(beta, option, live, width, duration, coef):
    out = np.zeros(width)
    for w in range(width):
        m = (option == w) & (live > 0)
        if duration > 0 and m.any():
            out[w] = coef * np_bernoulli_kl(beta[m].mean(), 1.0 / duration)
    return out


def _batch(nets, params, t=8, n=3, d=3, a=2, o=2):
    from oc_jax.core.rollout import Transition

    nxt = jnp.asarray(rng.normal(size=(t, n, d)).astype(np.float32))
    return Transition(
        obs=jnp.asarray(rng.normal(size=(t, n, d)).astype(np.float32)),
        option=jnp.asarray(rng.integers(0, o, size=(t, n)).astype(np.int32)),
        action=jnp.asarray(rng.normal(size=(t, n, a)).astype(np.float32)),
        log_prob=jnp.zeros((t, n)), reward=jnp.asarray(rng.normal(size=(t, n)).astype(np.float32)),
        terminated=jnp.asarray(rng.random((t, n)) < 0.2), truncated=jnp.zeros((t, n), bool),
        next_obs=nxt, next_q=nets.q(params, nxt), next_beta=nets.beta(params, nxt),
        option_terminated=jnp.asarray(rng.random((t, n)) < 0.3))


# --- beta floor ----------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 0.99), st.integers(0, 10_000))
def test_floored_beta_matches_numpy_and_bounds_the_duration(floor, seed):
    beta = np.random.default_rng(seed).random((7, 3)).astype(np.float32)
    got = np.asarray(selection.floored_beta(jnp.asarray(beta), jnp.float32(floor)))
    f = np.float32(floor)
    ref = beta if floor == 0 else f + (1 - f) * beta
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-7)
    assert np.all(got >= f - 1e-7) and np.all(got <= 1 + 1e-6)  # expected duration <= 1 / b
    if floor == 0:
        assert got.tobytes() == beta.tobytes()  # off: beta itself, bit for bit


def test_after_step_terminates_with_the_floored_beta():
    nets = make_networks(2, 2, (8,))
    params = nets.init(jax.random.PRNGKey(0), 3)
    obs = jnp.asarray(rng.normal(size=(4000, 3)).astype(np.float32))
    raw = np.asarray(nets.beta(params, obs))  # ~0.5 at init
    zeros = (jnp.zeros(4000, jnp.int32), obs, obs, jnp.zeros(4000, bool), jax.random.PRNGKey(1))
    step = jax.jit(lambda hp, *a: selection.after_step(nets, params, hp, *a))  # one compile
    b = 0.6
    term, _, _, nb = step(config.Config(beta_floor=b).hparams(), *zeros)
    np.testing.assert_allclose(nb, b + (1 - b) * raw, rtol=1e-6)
    # the draw uses it (4000 draws: sd of the rate ~0.008)
    assert abs(float(np.mean(term)) - float(np.mean(nb[:, 0]))) < 0.03
    off, _, _, nb0 = step(config.Config().hparams(), *zeros)
    assert np.asarray(nb0).tobytes() == raw.tobytes()
    assert abs(float(np.mean(off)) - float(np.mean(raw[:, 0]))) < 0.03
    assert float(np.mean(term)) - float(np.mean(off)) > 0.2


# --- termination rate prior ----------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.integers(1, 4), st.sampled_from([0.0, 1.0, 3.0, 10.0, 200.0]), st.floats(0.0, 5.0),
       st.integers(0, 10_000))
def test_rate_prior_matches_numpy(width, duration, coef, seed):
    r = np.random.default_rng(seed)
    n = 24
    beta = r.random(n).astype(np.float32)
    option = r.integers(0, width, n).astype(np.int32)
    live = (r.random(n) < 0.8).astype(np.float32)
    got = losses.termination_rate_prior(jnp.asarray(beta), jnp.asarray(option), jnp.asarray(live),
                                        width, jnp.float32(duration), jnp.float32(coef))
    ref = np_rate_prior(beta.astype(np.float64), option, live, width, duration, coef)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(st.floats(1.5, 100.0), st.floats(0.001, 0.999), st.integers(0, 10_000))
def test_rate_prior_pulls_the_mean_beta_toward_one_over_the_duration(duration, centre, seed):
    """d prior / d beta_i = coef / n_w * log(m (1 - p) / (p (1 - m))): its sign is that of
    m - 1/D, so a descent step moves each option's mean beta toward 1/D, and hardest near 0."""
    r = np.random.default_rng(seed)
    beta = np.clip(centre + 0.01 * r.normal(size=16), 1e-3, 1 - 1e-3).astype(np.float32)
    option, live = np.zeros(16, np.int32), np.ones(16, np.float32)

    def prior(b):
        return losses.termination_rate_prior(b, jnp.asarray(option), jnp.asarray(live), 1,
                                             jnp.float32(duration), jnp.float32(2.0)).sum()

    g = np.asarray(jax.grad(prior)(jnp.asarray(beta)))
    m, p = beta.astype(np.float64).mean(), 1 / duration
    ref = 2.0 / 16 * np.log(m * (1 - p) / (p * (1 - m)))
    np.testing.assert_allclose(g, ref, rtol=2e-3, atol=1e-5)
    assert np.all(np.sign(g) == np.sign(m - p)) or abs(m - p) < 1e-3


def test_rate_prior_and_floor_enter_the_option_critic_loss():
    nets = make_networks(2, 2, (8,))
    params = nets.init(jax.random.PRNGKey(5), 3)
    params["termination"] = jax.tree.map(lambda x: 50.0 * x, params["termination"])  # spread beta
    batch = _batch(nets, params)
    base = config.Config()
    mb = learner.prepare(nets, params, batch, base.hparams())
    loss = jax.jit(lambda hp: losses.option_critic_loss(params, nets, mb, hp))  # one compile
    off, m_off = loss(base.hparams())
    # the prior adds sum_w coef KL(Bern(mean beta_w) || Bern(1/D)) over each option's live arrivals
    d, coef = 4.0, 3.0
    on, _ = loss(base.replace(beta_target_duration=d, beta_reg_coef=coef).hparams())
    nb = np.asarray(nets.beta(params, mb.next_obs), np.float64)
    w = np.asarray(mb.option)
    beta = nb[np.arange(len(w)), w]
    live = 1 - np.asarray(mb.terminated, np.float64)
    ref = np_rate_prior(beta, w, live, 2, d, coef).sum()
    assert ref > 1e-3
    np.testing.assert_allclose(float(on - off), ref, rtol=1e-3, atol=1e-6)
    # the floor: the termination loss is (b + (1 - b) beta) * A on every sample
    b = 0.2
    _, m = loss(base.replace(beta_floor=b).hparams())
    adv = np.asarray(mb.termination_advantage, np.float64)
    np.testing.assert_allclose(float(m["loss/termination"]), np.mean((b + (1 - b) * beta) * adv),
                               rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(float(m_off["loss/termination"]), np.mean(beta * adv), rtol=1e-4,
                               atol=1e-6)
    # off: the loss and its gradient are those of the unchanged program, bit for bit
    again, _ = loss(base.replace(beta_reg_coef=7.0).hparams())
    assert np.asarray(again).tobytes() == np.asarray(off).tobytes()


# --- eta annealed --------------------------------------------------------------------------------
@settings(max_examples=20, deadline=None)
@given(st.floats(-1.0, 1.0).map(lambda x: round(x, 4)), st.integers(1, 50), st.data())
def test_eta_schedule_is_linear_to_zero_and_off_is_eta(eta, updates, data):
    cfg = config.Config(total_steps=2048 * updates, eta=eta)
    i = data.draw(st.integers(0, updates - 1))
    off = train.eta_schedule(cfg, cfg.hparams(), jnp.int32(i))
    assert np.asarray(off).tobytes() == np.asarray(cfg.hparams().eta).tobytes()
    on = train.eta_schedule(cfg, cfg.replace(anneal_eta=True).hparams(), jnp.int32(i))
    np.testing.assert_allclose(float(on), np.float32(eta) * (1 - i / updates), rtol=1e-5, atol=1e-7)


def test_annealed_eta_reaches_the_termination_advantage_of_the_update():
    """The update's termination advantage Q(s', w) - V(s') + eta uses the scheduled eta: two
    updates in, a run of 4 updates with anneal_eta logs the same advantages as eta * 1/2 fixed."""
    small = dict(total_steps=512, horizon=128, num_envs=2, num_minibatches=2, update_epochs=1,
                 hidden_sizes=(8,), env="probe_counter", num_options=2, diagnostics=True)
    cfg = config.Config(**small)
    tr = train.make_train(cfg)  # eta and anneal_eta are traced: one program for both
    step = jax.jit(tr.iteration)
    state = tr.init(jax.random.PRNGKey(0), cfg.hparams()).replace(iteration=jnp.int32(2))
    got = {name: np.asarray(step(state, cfg.replace(**kw).hparams())[1]["diag/term_adv_by_option"])
           for name, kw in (("anneal", dict(eta=0.4, anneal_eta=True)), ("fixed", dict(eta=0.2)))}
    np.testing.assert_allclose(got["anneal"], got["fixed"], rtol=1e-5, atol=1e-6)
    assert np.isfinite(got["fixed"]).any()


# --- config ----------------------------------------------------------------------------------------
def test_termination_switches_are_traced_and_validated():
    kinds = config.FIELD_KINDS
    for k in ("beta_floor", "beta_target_duration", "beta_reg_coef", "anneal_eta"):
        assert kinds[k] == "traced" and config.LEDGER[k].metadata["doc"]
    assert "anneal_eta" in config.TRACED_SWITCHES
    for bad, field in ((dict(beta_floor=1.0), "beta_floor"), (dict(beta_floor=-0.1), "beta_floor"),
                       (dict(beta_target_duration=0.5), "beta_target_duration"),
                       (dict(beta_target_duration=float("inf")), "beta_target_duration"),
                       (dict(beta_reg_coef=-1.0), "beta_reg_coef"), (dict(anneal_eta="x"), "anneal_eta"),
                       (dict(algo="ppo", num_options=1, beta_floor=0.1), "beta_floor")):
        with pytest.raises(config.ConfigError, match=f"'{field}'"):
            config.from_dict(bad)
