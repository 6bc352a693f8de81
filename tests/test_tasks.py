"""Gymnasium's v5 MuJoCo tasks on two engines: the C engine step for step against
`gymnasium.make(<id>)`, MJX against the C engine, and the `physics` field's rules.

The C engine (oc_jax/envs/native.py) is checked against Gymnasium itself: our reset state is set
into the gymnasium env (`set_state(qpos, qvel)`), the same actions (our float32 ctrl) are stepped in
both, and every step's observation (float32), reward (to float32 rounding) and termination flag
must agree, over calm, random and aggressive action sequences, several episodes each, every task.
"""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
gymnasium = pytest.importorskip("gymnasium")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from oc_jax.core.config import Config, ConfigError  # noqa: E402
from oc_jax.envs import registry  # noqa: E402
from oc_jax.envs.native import NativeEnv, pack, unpack  # noqa: E402
from oc_jax.envs.tasks import TASK_SIZES, TASKS  # noqa: E402

MJX_LACKS, UnknownEnvError = registry.MJX_LACKS, registry.UnknownEnvError
env_engines, env_sizes, make_env = registry.env_engines, registry.env_sizes, registry.make_env
resolve_physics = registry.resolve_physics

_COMPILED: dict = {}


def _rollout_fn(env, steps: int):
    """jit(key, actions [T, A]) -> reset state, obs [T, D], reward [T], terminated [T] (bare env, no
    wrappers: after a termination the physics just goes on, the comparison stops there)."""
    key = (type(env).__name__, env.task.id, steps)
    if key not in _COMPILED:
        def run(rng, actions):
            s0 = env.reset(rng)

            def step(s, a):
                s = env.step(s, a)
                return s, (s.obs, s.reward, s.terminated)

            _, out = jax.lax.scan(step, s0, actions)
            return s0, out

        _COMPILED[key] = jax.jit(run)
    return _COMPILED[key]


def actions_of(style: str, rng: np.random.Generator, steps: int, size: int) -> np.ndarray:
    """[steps, size] actions in [-1, 1]: calm (small, smooth), random (uniform), aggressive (bang-bang)."""
    if style == "calm":
        return np.clip(np.cumsum(rng.normal(0, 0.05, (steps, size)), axis=0), -0.3, 0.3)
    if style == "random":
        return rng.uniform(-1, 1, (steps, size))
    return np.sign(rng.uniform(-1, 1, (steps, size)))


def compare_with_gymnasium(task_id: str, actions: np.ndarray, seed: int, gym_env=None) -> int:
    """One episode (up to len(actions) steps or the first termination) in both; asserts agreement.
    Returns the steps compared."""
    env = NativeEnv(TASKS[task_id])
    run = _rollout_fn(env, actions.shape[0])
    s0, (obs, reward, term) = jax.device_get(run(jax.random.PRNGKey(seed),
                                                 jnp.asarray(actions, jnp.float32)))
    g = gym_env if gym_env is not None else gymnasium.make(task_id)
    g.reset(seed=seed)
    qpos, qvel = env.engine.qpos_qvel(np.asarray(s0.inner))
    g.unwrapped.set_state(qpos, qvel)
    np.testing.assert_array_equal(np.asarray(s0.obs), g.unwrapped._get_obs().astype(np.float32))
    ctrl = np.asarray(env.engine.ctrl_mid + env.engine.ctrl_half * actions.astype(np.float32),
                      np.float32)
    for t in range(actions.shape[0]):
        o, r, terminated, truncated, _ = g.step(ctrl[t])
        # observations: the same float64 physics, rounded to float32
        np.testing.assert_array_equal(obs[t], np.asarray(o, np.float32), err_msg=f"{task_id} t={t}")
        np.testing.assert_allclose(reward[t], r, rtol=2e-6, atol=2e-6, err_msg=f"{task_id} t={t}")
        assert bool(term[t]) == bool(terminated), (task_id, t)
        assert not truncated  # gymnasium's TimeLimit is at 1000 steps
        if terminated:
            return t + 1
    return actions.shape[0]


def compare_styles(task_id: str, episodes: int, steps: int, rng_seed: int, seed_base: int) -> None:
    """`episodes` episodes of each action style (calm, random, aggressive) against gymnasium."""
    rng = np.random.default_rng(rng_seed)
    g = gymnasium.make(task_id)
    size = TASK_SIZES[task_id][1]
    for i, style in enumerate(("calm", "random", "aggressive")):
        for ep in range(episodes):
            compare_with_gymnasium(task_id, actions_of(style, rng, steps, size),
                                   seed_base + 10 * i + ep, g)


@pytest.mark.parametrize("task_id", list(TASKS))
def test_native_engine_equals_gymnasium_step_for_step(task_id):
    """Short version (default suite): 2 episodes x 3 action styles x 60 steps per task."""
    compare_styles(task_id, episodes=2, steps=60, rng_seed=0, seed_base=0)


@pytest.mark.slow
@pytest.mark.parametrize("task_id", list(TASKS))
def test_native_engine_equals_gymnasium_long(task_id):
    """Longer: 5 episodes x 3 styles x 1000 steps (or to termination) per task."""
    compare_styles(task_id, episodes=5, steps=1000, rng_seed=1, seed_base=100)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task_id=st.sampled_from(["Walker2d-v5", "Hopper-v5", "Ant-v5"]),
       seed=st.integers(0, 2**16),
       raw=st.lists(st.floats(-1.5, 1.5, allow_nan=False, width=32), min_size=40 * 8, max_size=40 * 8))
def test_native_engine_equals_gymnasium_on_generated_actions(task_id, seed, raw):
    """Any action sequence (values beyond [-1, 1] included: the env clips nothing, ctrl limits do)."""
    size = TASK_SIZES[task_id][1]
    actions = np.clip(np.asarray(raw, np.float32).reshape(40, 8)[:, :size], -1, 1)
    compare_with_gymnasium(task_id, actions, seed)


def test_task_sizes_match_the_models_and_the_registry():
    for task_id, (obs, act) in TASK_SIZES.items():
        env = NativeEnv(TASKS[task_id])
        assert (env.observation_size, env.action_size) == (obs, act)
        g = gymnasium.make(task_id)
        assert g.observation_space.shape == (obs,) and g.action_space.shape == (act,)
        assert env_sizes(task_id) == (obs, act)


def test_carried_state_is_lossless_and_the_step_is_pure():
    """The uint32 carry holds MuJoCo's float64 state bit for bit; stepping the same (state, action)
    twice, or after stepping other envs, gives the same bits."""
    env = NativeEnv(TASKS["Walker2d-v5"])
    keys = jax.random.split(jax.random.PRNGKey(3), 5)
    s = jax.jit(jax.vmap(env.reset))(keys)
    a = jax.random.uniform(jax.random.PRNGKey(4), (5, 6), minval=-1, maxval=1)
    step = jax.jit(jax.vmap(env.step))
    s1 = step(s, a)
    step(jax.tree.map(lambda x: x[::-1], s), a)  # other states through the same scratch data
    s2 = step(s, a)
    np.testing.assert_array_equal(np.asarray(s1.inner), np.asarray(s2.inner))
    one = jax.jit(env.step)(jax.tree.map(lambda x: x[2], s), a[2])  # unbatched == batched
    np.testing.assert_array_equal(np.asarray(one.inner), np.asarray(s1.inner[2]))
    x = env.engine.mj_state(np.asarray(s1.inner))
    assert x.dtype == np.float64 and x.shape == (5, env.engine.nstate)


def test_threaded_batches_equal_the_plain_loop():
    from oc_jax.envs.native import NativeEngine

    task = TASKS["Ant-v5"]
    plain, threaded = NativeEngine(task, threads=1), NativeEngine(task, threads=3, threads_from=1)
    rng = np.random.default_rng(0)
    n = 7
    state, _ = plain.reset(rng.uniform(-0.1, 0.1, (n, plain.m.nq)).astype(np.float32),
                           rng.normal(0, 0.1, (n, plain.m.nv)).astype(np.float32))
    ctrl = rng.uniform(-1, 1, (n, plain.m.nu)).astype(np.float32)
    for a, b in zip(plain.step(state, ctrl), threaded.step(state, ctrl)):
        np.testing.assert_array_equal(a, b)


def test_the_pool_takes_a_batch_only_when_each_thread_gets_enough_physics(monkeypatch):
    """`chunks(n)`: one thread until each of k threads would get POOL_MIN_WORK_S of physics (by
    the engine's timed `step_cost_s`); a fixed OC_JAX_NATIVE_THREADS_FROM replaces the rule."""
    from oc_jax.envs import native

    monkeypatch.delenv("OC_JAX_NATIVE_THREADS_FROM", raising=False)
    e = native.NativeEngine(TASKS["InvertedPendulum-v5"], threads=2)
    assert e.threads_from is None and e.step_cost_s > 0
    e.step_cost_s = native.POOL_MIN_WORK_S / 4
    assert [e.chunks(n) for n in (1, 4, 7, 8, 64)] == [1, 1, 1, 2, 2]
    e.threads = 8
    assert [e.chunks(n) for n in (8, 12, 64)] == [2, 3, 8]
    monkeypatch.setenv("OC_JAX_NATIVE_THREADS_FROM", "16")
    fixed = native.NativeEngine(TASKS["InvertedPendulum-v5"], threads=4)
    assert fixed.step_cost_s == 0.0 and [fixed.chunks(n) for n in (8, 16, 64)] == [1, 4, 4]


@pytest.mark.parametrize("task_id", ["Walker2d-v5", "InvertedPendulum-v5"])
def test_fused_step_and_reset_equals_the_two_calls(task_id, monkeypatch):
    """The auto-reset's per-step pair in one callback (`NativeEnv.step_and_reset`, which resets
    only the envs whose episode ends) gives the same bits as `step` and `reset` called apart
    (`Env.step_and_reset`), wrapped as training wraps it (episodes end and reset inside the 120
    steps; a 30-step time limit truncates too), and each step of the wrapped env is one callback."""
    from oc_jax.envs.base import Env, wrap

    def run(env):
        def go(key, acts):
            s = jax.vmap(env.reset)(jax.random.split(key, 4))

            def f(s, a):
                s = jax.vmap(env.step)(s, a)
                return s, (s.obs, s.reward, s.terminated, s.truncated, s.inner, s.final_obs)

            return jax.lax.scan(f, s, acts)[1]

        acts = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (120, 4, env.action_size)),
                           jnp.float32)
        return jax.device_get(jax.jit(go)(jax.random.PRNGKey(3), acts))

    calls = []
    engine = NativeEnv(TASKS[task_id]).engine
    real_pair = engine.step_reset_packed
    monkeypatch.setattr(engine, "step_reset_packed",
                        lambda *a: calls.append("pair") or real_pair(*a))
    fused = run(wrap(NativeEnv(TASKS[task_id]), 30))
    assert calls.count("pair") == 120  # one callback per step
    monkeypatch.setattr(NativeEnv, "step_and_reset", Env.step_and_reset)
    apart = run(wrap(NativeEnv(TASKS[task_id]), 30))
    assert calls.count("pair") == 120  # the two-call path never used the pair
    assert fused[2].any() or fused[3].any()  # episodes ended inside the window
    for a, b in zip(fused, apart):
        np.testing.assert_array_equal(a, b)


def test_vmapped_seeds_reach_one_batched_callback(monkeypatch):
    """Under vmap over seeds and envs the callback gets the whole [S, N] batch in one call."""
    env = NativeEnv(TASKS["InvertedPendulum-v5"])
    calls = []
    real = env.engine.step

    def spy(state, ctrl):
        calls.append(state.shape)
        return real(state, ctrl)

    monkeypatch.setattr(env.engine, "step", spy)
    keys = jax.random.split(jax.random.PRNGKey(0), 6).reshape(2, 3, 2)
    s = jax.vmap(jax.vmap(env.reset))(keys)
    jax.jit(jax.vmap(jax.vmap(env.step)))(s, jnp.zeros((2, 3, 1)))
    assert calls == [(2, 3, s.inner.shape[-1])]


# --- the physics field ------------------------------------------------------------------------------
def test_physics_resolution_and_its_errors():
    assert resolve_physics("Walker2d-v5", "auto", "cpu") == "native"
    assert resolve_physics("Walker2d-v5", "auto", "gpu") == "mjx"
    assert resolve_physics("walker2d", "auto", "cpu") == "mjx"  # brax ports: MJX only
    assert resolve_physics("quadx_waypoints", "auto", "cpu") is None
    assert env_engines("Humanoid-v5") == ("native",) and "Humanoid-v5" in MJX_LACKS
    with pytest.raises(UnknownEnvError, match="CPU device only"):
        resolve_physics("Walker2d-v5", "native", "gpu")
    with pytest.raises(UnknownEnvError, match="lacks"):
        resolve_physics("Humanoid-v5", "auto", "gpu")
    for env, physics, msg in (("walker2d", "native", "runs on physics: mjx"),
                              ("Humanoid-v5", "mjx", "MJX lacks"),
                              ("quadx_waypoints", "mjx", "must be auto"),
                              ("gym:Walker2d-v5", "native", "auto with a host env"),
                              ("Walker2d-v5", "bullet", "one of auto, native, mjx")):
        with pytest.raises(ConfigError, match=msg) as e:
            registry.check_config(Config(env=env, physics=physics))
        assert "physics" in str(e.value) and "\n" not in str(e.value)


@settings(max_examples=60, deadline=None)
@given(env=st.sampled_from(list(registry.known_envs()) + ["gym:Walker2d-v5", "pyflyt:QuadX-Waypoints-v4"]),
       physics=st.sampled_from(registry.PHYSICS))
def test_a_config_takes_exactly_the_engines_its_env_has(env, physics):
    ok = physics == "auto" or (not registry.is_host_env(env) and physics in env_engines(env))
    try:
        registry.check_config(Config(env=env, physics=physics))
        assert ok, (env, physics)
    except ConfigError as e:
        assert not ok and "'physics'" in str(e), (env, physics, e)


def test_mjx_lacks_exactly_the_listed_tasks():
    from oc_jax.envs.mjx_engine import EngineUnsupported, put_model

    for task_id, task in TASKS.items():
        if task_id in MJX_LACKS:
            with pytest.raises(EngineUnsupported, match="cannot run on physics: mjx"):
                put_model(task)
        else:
            put_model(task)


@pytest.mark.parametrize("argv, msg", [
    (["--set", "env=walker2d", "physics=native"], "runs on physics: mjx"),
    (["--set", "env=Humanoid-v5", "physics=mjx"], "MJX lacks"),
    (["--set", "env=Walker2d-v5", "physics=warp"], "one of auto, native, mjx"),
])
def test_bad_physics_is_one_line_exit_2_before_any_folder(argv, msg, tmp_path, capsys):
    from oc_jax.cli import main

    out = tmp_path / "run"
    assert main(["train", "--no-progress", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1 and not out.exists()


def test_native_on_a_gpu_and_an_unreadable_model_are_exit_2(tmp_path, capsys, monkeypatch):
    from oc_jax.cli import main
    from oc_jax.envs import tasks

    out = tmp_path / "run"
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert main(["train", "--no-progress", "--out", str(out), "--set", "env=Walker2d-v5",
                 "physics=native"]) == 2
    err = capsys.readouterr().err.strip()
    assert "CPU device only" in err and len(err.splitlines()) == 1 and not out.exists()
    monkeypatch.undo()
    bad = tmp_path / "assets"
    bad.mkdir()
    (bad / "walker2d_v5.xml").write_text("<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>")
    monkeypatch.setattr(tasks, "assets_dir", lambda: str(bad))
    for xml in ("walker2d_v5.xml", "hopper.xml"):  # invalid, then missing
        assert main(["train", "--no-progress", "--out", str(out), "--set",
                     f"env={'Walker2d-v5' if xml.startswith('walker') else 'Hopper-v5'}"]) == 2
        err = capsys.readouterr().err.strip()
        assert "cannot load its model" in err and len(err.splitlines()) == 1 and not out.exists()


def test_make_env_picks_the_engine():
    from oc_jax.envs.mjx_engine import MJXTaskEnv

    assert isinstance(make_env("Hopper-v5").unwrapped, NativeEnv)  # CPU tests: auto -> native
    assert isinstance(make_env("Hopper-v5", physics="mjx").unwrapped, MJXTaskEnv)


# --- MJX against the C engine -------------------------------------------------------------------------
def mjx_vs_native(task_id: str, steps: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """Per-step max |obs_mjx - obs_native| / (1 + |obs_native|) from the same reset and actions, up
    to the first termination of either (and whether the flags agreed until then)."""
    from oc_jax.envs.mjx_engine import MJXTaskEnv

    nat, mx = NativeEnv(TASKS[task_id]), MJXTaskEnv(TASKS[task_id])
    actions = jnp.asarray(actions_of("random", np.random.default_rng(seed), steps,
                                     nat.action_size), jnp.float32)
    key = jax.random.PRNGKey(seed)
    _, (on, rn, tn) = jax.device_get(_rollout_fn(nat, steps)(key, actions))
    _, (om, rm, tm) = jax.device_get(_rollout_fn(mx, steps)(key, actions))
    end = steps
    if tn.any() or tm.any():
        end = int(min(np.argmax(tn) if tn.any() else steps, np.argmax(tm) if tm.any() else steps)) + 1
    err = np.abs(om[:end] - on[:end]).max(axis=1) / (1 + np.abs(on[:end]).max(axis=1))
    return err, int((tn[:end] == tm[:end]).all())


MJX_TOL = {"InvertedPendulum-v5": 1e-4, "Walker2d-v5": 1e-2, "Hopper-v5": 1e-2,
           "HalfCheetah-v5": 1e-2, "Ant-v5": 5e-2}  # relative obs error over the first 5 steps


def test_mjx_engine_traces_every_task_it_has():
    """Default suite (no MJX compile; the slow tests below run every task): reset and step trace
    to the registry's sizes and dtypes."""
    from oc_jax.envs.mjx_engine import MJXTaskEnv

    for task_id in ("InvertedPendulum-v5", "Ant-v5"):  # Ant: contact forces (rne_postconstraint)
        env = MJXTaskEnv(TASKS[task_id])
        s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
        s1 = jax.eval_shape(env.step, s, jnp.zeros(env.action_size))
        assert s1.obs.shape == (TASK_SIZES[task_id][0],) and s1.obs.dtype == jnp.float32
        assert s1.reward.shape == () and s1.terminated.dtype == jnp.bool_
        assert jax.tree.structure(s) == jax.tree.structure(s1)


@pytest.mark.slow
@pytest.mark.parametrize("task_id", [t for t in TASKS if t not in MJX_LACKS])
def test_mjx_engine_agrees_with_the_native_engine(task_id):
    err, flags = mjx_vs_native(task_id, 5)
    assert flags and err.max() < MJX_TOL[task_id], err


# --- bad input, generated: the engine rules on every device, unreadable model files ---------------------
def _engine_oracle(env: str, physics: str, backend: str) -> bool:
    """Whether `env` can run with `physics` on a `backend` device, from the rules as stated (not from
    the registry's code): a Gymnasium task runs natively on a CPU only and on MJX unless MJX lacks it,
    auto picking native on a CPU and MJX elsewhere; a brax port runs on MJX only; other envs take
    auto only."""
    if env in TASKS:
        native_ok, mjx_ok = backend == "cpu", env not in MJX_LACKS
        return {"native": native_ok, "mjx": mjx_ok,
                "auto": native_ok if backend == "cpu" else mjx_ok}[physics]
    if env in registry.BRAX_ENVS:
        return physics in ("auto", "mjx")
    return physics == "auto"


_ENV_NAMES = [n for n in registry.known_envs() if n not in registry.BRAX_ENVS] + ["walker2d", "hopper"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(env=st.sampled_from(_ENV_NAMES), physics=st.sampled_from(registry.PHYSICS),
       backend=st.sampled_from(["cpu", "gpu", "tpu"]))
def test_engine_rules_on_every_device_exit_2_one_line_no_folder(env, physics, backend, tmp_path,
                                                                monkeypatch, capsys):
    """The device is simulated by replacing JAX's backend query; a combination the rules refuse is
    exit 2 with one line naming the physics field and no run folder; one they allow passes the
    pre-flight env check (the run itself is not started)."""
    from oc_jax.cli import main
    from oc_jax.run import preflight

    monkeypatch.setattr(jax, "default_backend", lambda: backend)
    ok = _engine_oracle(env, physics, backend)
    if ok:
        preflight.check_env(Config(env=env, physics=physics))
        return
    out = tmp_path / f"run_{env}_{physics}_{backend}"
    assert main(["train", "--no-progress", "--out", str(out), "--set", f"env={env}",
                 f"physics={physics}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'physics'" in err and not out.exists(), err


_REAL_XML: dict[str, str] = {}


def _real_xml(task_id: str) -> str:
    """Gymnasium's model file of the task, read before any test replaces the assets folder."""
    from oc_jax.envs import tasks

    if not _REAL_XML:
        _REAL_XML.update({t: Path(tasks.model_path(TASKS[t])).read_text() for t in TASKS})
    return _REAL_XML[task_id]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(task_id=st.sampled_from(list(TASKS)), physics=st.sampled_from(["auto", "native"]),
       damage=st.one_of(
           st.tuples(st.just("truncated"), st.floats(0.0, 0.95)),
           st.tuples(st.just("bytes"), st.binary(min_size=0, max_size=200)),
           st.tuples(st.just("missing"), st.none()),
           st.tuples(st.just("folder"), st.none())))
def test_an_unreadable_model_is_exit_2_one_line_no_folder(task_id, physics, damage, tmp_path,
                                                          monkeypatch, capfd):
    """Gymnasium's model file of the task replaced by a truncated copy, random bytes, nothing, or a
    folder: exit 2, one line naming the env and its model (MuJoCo's own C-level output included,
    hence capfd), no run folder."""
    import tempfile

    from oc_jax.cli import main
    from oc_jax.envs import tasks

    kind, arg = damage
    xml = _real_xml(task_id)
    assets = Path(tempfile.mkdtemp(dir=tmp_path))
    target = assets / TASKS[task_id].xml
    if kind == "truncated":
        target.write_text(xml[:int(arg * (len(xml) - len("</mujoco>") - 2))])
    elif kind == "bytes":
        target.write_bytes(arg)
    elif kind == "folder":
        target.mkdir()
    monkeypatch.setattr(tasks, "assets_dir", lambda: str(assets))
    out = assets / "run"
    assert main(["train", "--no-progress", "--out", str(out), "--set", f"env={task_id}",
                 f"physics={physics}"]) == 2
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot load its model" in err and task_id in err, err
    assert not out.exists()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=12), st.integers(0, 5),
       st.integers(1, 3))
def test_pack_and_unpack_keep_every_bit(words, width, batch):
    """The callbacks' one-operand layout is lossless for any float32 bits (NaN payloads, -0.0,
    denormals), uint32 and bools, for scalar and vector parts, under a batch dimension."""
    rng = np.random.default_rng(len(words) + width)
    u = jnp.asarray(np.resize(np.asarray(words, np.uint32), (batch, len(words))))
    f = jax.lax.bitcast_convert_type(jnp.asarray(
        np.resize(np.asarray(words[::-1], np.uint32), (batch, max(width, 1)))), jnp.float32)
    f = f if width else f[:, 0]
    b = jnp.asarray(rng.integers(0, 2, batch).astype(bool))
    layout = ((len(words), jnp.uint32), (width, jnp.float32), (0, jnp.bool_))
    x = pack(u, f if width else f[:, None], b[:, None])
    assert x.dtype == jnp.uint32 and x.shape == (batch, len(words) + max(width, 1) + 1)
    u2, f2, b2 = unpack(x, layout)
    np.testing.assert_array_equal(np.asarray(u2), np.asarray(u))
    assert np.asarray(f2).view(np.uint32).tolist() == np.asarray(f).view(np.uint32).tolist()
    np.testing.assert_array_equal(np.asarray(b2), np.asarray(b))
