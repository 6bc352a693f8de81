"""The QuadX-Waypoints twin (oc_jax/envs/quadx.py) step by step against PyFlyt 0.29.0 itself.

One PyFlyt recording per action sequence and one twin compile (a 310-step replay scan) are shared by
the module. The tolerances are the errors measured with experiments/validate/quadx_validate.py (5 episodes
per sequence, float32 twin vs float64 PyBullet) times ~5-10; see docs/quadx.md for the numbers.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("PyFlyt")

from experiments.validate import quadx_validate as qv  # noqa: E402
from oc_jax.envs import make_env, quadx  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pyflyt_env():
    env = qv.make_pyflyt()
    yield env
    env.close()


@pytest.fixture(scope="module")
def replays(pyflyt_env):
    out = {}
    for kind in qv.SEQUENCES:
        ref = qv.record_pyflyt(kind, 0, 310, env=pyflyt_env)
        out[kind] = (ref, qv.replay_twin(ref["targets"], ref["actions"]))
    return out


def test_parameters_are_pyflyts_cf2x(pyflyt_env):
    import yaml

    pyflyt_env.reset(seed=0)
    drone = pyflyt_env.unwrapped.env.drones[0]
    with open(drone.param_path) as f:
        p = yaml.safe_load(f)
    m, d, c = p["motor_params"], p["drag_params"], p["control_params"]["ang_vel"]
    assert (quadx.THRUST_COEF, quadx.TORQUE_COEF, quadx.MOTOR_TAU, quadx.NOISE_RATIO, quadx.TOTAL_THRUST) == (
        m["thrust_coef"], m["torque_coef"], m["tau"], m["noise_ratio"], m["total_thrust"])
    assert quadx.DRAG_CONST == pytest.approx(0.5 * 1.225 * d["drag_coef_xyz"] * d["drag_area_xyz"])
    assert quadx.DRAG_COEF_PQR == d["drag_coef_pqr"]
    assert (list(quadx.KP), list(quadx.KI), list(quadx.KD)) == (c["kp"], c["ki"], c["kd"])
    np.testing.assert_array_equal(np.array(quadx.MOTOR_MAP), drone.motor_map)
    np.testing.assert_allclose(quadx.MAX_RPM, drone.motors.max_rpm[0])
    assert tuple(np.sign(drone.motors.torque_coef[:, 0])) == quadx.MOTOR_TORQUE_SIGN
    info = pyflyt_env.unwrapped.env.getDynamicsInfo(drone.Id, -1)
    assert info[0] == quadx.MASS and tuple(info[2]) == pytest.approx(quadx.INERTIA)
    assert pyflyt_env.observation_space.shape == (quadx.OBS_SIZE,)
    np.testing.assert_allclose(pyflyt_env.action_space.low, quadx.ACTION_LOW)
    np.testing.assert_allclose(pyflyt_env.action_space.high, quadx.ACTION_HIGH)


def test_rotation_helpers_match_pybullet():
    import pybullet as p

    rng = np.random.default_rng(0)
    qs = rng.normal(size=(20, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    for q in qs:
        e = np.asarray(quadx.euler_from_quat(jnp.asarray(q, jnp.float32)))
        np.testing.assert_allclose(e, p.getEulerFromQuaternion(q), atol=2e-6)
        np.testing.assert_allclose(np.asarray(quadx.quat_from_euler(jnp.asarray(e))),
                                   p.getQuaternionFromEuler(e), atol=2e-6)
        np.testing.assert_allclose(np.asarray(quadx.quat_to_matrix(jnp.asarray(q, jnp.float32))).ravel(),
                                   p.getMatrixFromQuaternion(q), atol=2e-6)


def test_action_scaling_is_the_host_adapters():
    from oc_jax.envs.host_pool import HostVecEnv

    vec = HostVecEnv("pyflyt:QuadX-Waypoints-v4", 1)
    try:
        a = np.array([[-1.5, -0.3, 0.7, 1.2], [0.0, 1.0, -1.0, -0.2]])
        for row in a:
            np.testing.assert_allclose(np.asarray(quadx.QuadXWaypoints().scale_action(jnp.asarray(row))),
                                       vec.scale_action(row), rtol=1e-6, atol=1e-6)
    finally:
        vec.close()


def test_initial_observation_matches(replays):
    ref, twin = replays["hover"]
    np.testing.assert_allclose(twin["obs"][0], ref["obs"][0], atol=1e-6)


@pytest.mark.parametrize("kind", qv.SEQUENCES)
def test_replay_matches_pyflyt_step_by_step(replays, kind):
    """Noise off, same initial state, targets and actions: positions, attitudes, velocities, rewards
    and end flags at every step. Measured (5 episodes each): position error <= 1.2e-4 m after 1 s and
    <= 4.1e-4 m after 5 s, rewards <= 4.4e-5 before the last step; flags identical."""
    ref, twin = replays[kind]
    e = qv.compare(ref, twin)
    assert e["first_flag_mismatch"] == -1  # terminated / truncated identical at every step
    n = e["steps"]
    assert bool(ref["terminated"][-1] or ref["truncated"][-1])  # every sequence ends its episode
    body = slice(0, n)  # all steps before the last (the last may include Bullet's contact response)
    assert e["pos"][body].max() < 5e-3
    assert e["quat"][body].max() < 1e-5
    assert e["lin_vel"][body].max() < 2e-2
    assert e["ang_vel"][body].max() < 1e-4
    assert e["reward"][body].max() < 1e-4
    assert e["reward"][-1] < 1e-2  # the end step: -100 / +100 plus bonus terms of the final state
    if n > 30:
        assert e["pos"][30] < 5e-4  # after 1 s
    if n > 150:
        assert e["pos"][150] < 3e-3  # after 5 s
    np.testing.assert_array_equal(twin["reached"], ref["reached"])


def test_sequences_cover_every_episode_end(replays):
    """hover: truncated by the time limit on step 302; waypoints: all 4 targets reached (truncation,
    as PyFlyt); aggressive / random: terminated (crash or out of the dome)."""
    hover, wp = replays["hover"][0], replays["waypoints"][0]
    assert len(hover["reward"]) == quadx.MAX_STEPS + 2 and hover["truncated"][-1]
    assert wp["truncated"][-1] and wp["reached"][-1] == quadx.NUM_TARGETS
    assert (wp["reward"] >= 100.0).sum() == quadx.NUM_TARGETS  # +100, then bonus of later control steps
    for kind in ("aggressive", "random"):
        assert replays[kind][0]["terminated"][-1]


def test_registered_env_vmaps_and_autoresets():
    env = make_env("quadx_waypoints")
    n = 4
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    assert states.obs.shape == (n, quadx.OBS_SIZE) and states.obs.dtype == jnp.float32

    def body(s, k):
        s = jax.vmap(env.step)(s, jax.random.uniform(k, (n, 4), minval=-1.0, maxval=1.0))
        return s, (s.done, s.reward, s.info["episode_length"])

    s, (done, reward, length) = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(
        jax.random.PRNGKey(1), 120)))(states)
    assert np.isfinite(np.asarray(reward)).all() and np.isfinite(np.asarray(s.obs)).all()
    done, length = np.asarray(done), np.asarray(length)
    assert done.any(axis=0).all()  # random flight ends every episode within 4 s
    assert (length[done] > 0).all()
    starts = np.asarray(s.inner.drone.pos)
    assert np.isfinite(starts).all()


@pytest.mark.slow
def test_noise_on_distribution_matches_pyflyt():
    """Motor noise on in both: under a uniform random policy, mean episode length and return agree
    within their 95 % intervals (measured: see docs/quadx.md)."""
    res = qv.distribution(200)
    for key in ("length", "return"):
        py, tw = res["pyflyt"][key], res["twin"][key]
        half = (py["ci95"][1] - py["ci95"][0]) / 2 + (tw["ci95"][1] - tw["ci95"][0]) / 2
        assert abs(py["mean"] - tw["mean"]) < half, (key, py, tw)
