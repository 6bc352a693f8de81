"""The trainer on the C engine (physics: native): vmapped seeds equal separate runs, hyper-parameters
vmap, a resumed run is bit-identical to an uninterrupted one, packed option counts equal their plain
programs, and sharding over CPU devices equals one device.

The sharding check needs several devices, so it runs in a subprocess with
XLA_FLAGS=--xla_force_host_platform_device_count=2: this file doubles as that worker
(`python tests/test_native_train.py WORKDIR`).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NATIVE = dict(env="InvertedPendulum-v5", physics="native", num_envs=4, horizon=64,
              num_minibatches=4, update_epochs=2, hidden_sizes=(16, 16), iters_per_chunk=2,
              episode_length=50)


def _worker(work: Path) -> None:
    import jax

    jax.config.update("jax_default_matmul_precision", "highest")  # as tests/conftest.py
    from oc_jax.core.config import Config
    from oc_jax.run import runner

    assert jax.device_count() == 2, jax.devices()
    cfg = Config(**NATIVE, total_steps=64 * 4, num_seeds=2, checkpoint_every=0)
    for name, c in {"one": cfg.replace(devices=1), "seeds2": cfg.replace(devices=2),
                    "envs2": cfg.replace(num_seeds=1, devices=2),
                    "envs1": cfg.replace(num_seeds=1, devices=1)}.items():
        runner.run(c, work / name, progress=False)
    (work / "done").write_text("ok")


if __name__ == "__main__":
    _worker(Path(sys.argv[1]))
    sys.exit(0)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

pytest.importorskip("mujoco")

from oc_jax.core.config import Config  # noqa: E402
from oc_jax.core.train import make_train, seed_keys  # noqa: E402
from oc_jax.envs.native import NativeEnv  # noqa: E402
from oc_jax.run import checkpoint, drivers, runner  # noqa: E402


# The equivalences below hold for any env by construction (tests/test_train.py checks them in the
# default suite); on the C engine they run with `-m slow`, as they compile 3-4 programs whose
# callbacks JAX's compilation cache cannot keep. The resume test stays in the default suite: the
# bit-cast float64 state through a checkpoint is the C engine's own.
@pytest.mark.slow
def test_native_vmapped_seeds_equal_separate_runs_and_hparams_vmap():
    """Three compiles: 2 seeds vmapped, 1 seed, and (seed, lr) pairs vmapped."""
    cfg = Config(**NATIVE, total_steps=64 * 3)
    tr = make_train(cfg)
    assert isinstance(tr.env.unwrapped, NativeEnv)
    hp = cfg.hparams()
    run = jax.jit(jax.vmap(tr.train, in_axes=(0, None)))
    keys = seed_keys(5, 2)
    _, m = run(keys, hp)
    for i in range(2):
        _, alone = run(keys[i:i + 1], hp)
        for k in ("loss/critic", "loss/policy", "episode_return", "episode_length", "reward_mean"):
            np.testing.assert_allclose(m[k][i], alone[k][0], rtol=1e-4, atol=1e-5, err_msg=k)
    _, again = run(keys, hp)
    for k in m:
        np.testing.assert_array_equal(np.asarray(m[k]), np.asarray(again[k]))
    assert not np.allclose(m["loss/critic"][0], m["loss/critic"][1])
    # (seed, lr) vmapped through one program: the default-lr row equals the seeds-only run
    hps = jax.tree.map(lambda x: jnp.stack([x, x]), hp).replace(lr=jnp.asarray([hp.lr, 1e-2]))
    _, mh = jax.jit(jax.vmap(tr.train))(jnp.stack([keys[0]] * 2), hps)
    np.testing.assert_allclose(mh["loss/critic"][0], m["loss/critic"][0], rtol=1e-4, atol=1e-6)
    assert not np.allclose(mh["loss/critic"][1], mh["loss/critic"][0])


def test_native_interrupted_then_resumed_equals_uninterrupted(tmp_path):
    cfg = Config(**NATIVE, total_steps=64 * 6, num_seeds=2, checkpoint_every=1)
    runner.run(cfg, tmp_path / "a", progress=False)
    runner.run(cfg, tmp_path / "b", progress=False, stop_after=1)
    assert checkpoint.latest(tmp_path / "b") == 1
    runner.run(cfg, tmp_path / "b", progress=False, resume=True)
    a, b = (tmp_path / "a/metrics.jsonl").read_text(), (tmp_path / "b/metrics.jsonl").read_text()
    assert a == b and len(a.splitlines()) == 2 * 6
    tr = make_train(cfg)
    abstract = jax.eval_shape(jax.vmap(tr.init, in_axes=(0, None)), seed_keys(0, 2), cfg.hparams())
    (sa, _), (sb, _) = (drivers.restore_device(tmp_path / "a", abstract),
                        drivers.restore_device(tmp_path / "b", abstract))
    inner = sa.actor.env_state.inner
    assert inner.dtype == jnp.uint32  # MuJoCo's float64 state, bit-cast
    for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.slow
def test_native_packed_option_counts_equal_plain_programs():
    from oc_jax.core.analysis import cut_options

    base = dict({k: v for k, v in NATIVE.items()}, total_steps=64 * 2, epsilon=0.5)
    padded = Config(**base, num_options=4, max_options=4)
    tr = make_train(padded)
    key = jax.random.PRNGKey(7)
    ks = (1, 2, 4)
    hp = jax.tree.map(lambda *x: jnp.stack(x), *[padded.replace(num_options=k).hparams() for k in ks])
    init = jax.jit(jax.vmap(tr.init))(jnp.stack([key] * len(ks)), hp)
    _, m = jax.device_get(jax.jit(jax.vmap(tr.train_chunk))(init, hp))
    for i, k in enumerate(ks):
        plain = Config(**base, num_options=k)
        ptr = make_train(plain)
        _, mp = jax.device_get(jax.jit(ptr.train_chunk)(jax.jit(ptr.init)(key, plain.hparams()),
                                                       plain.hparams()))
        mine = cut_options({n: v[i] for n, v in m.items()}, k, axis=1)
        for n in mp:
            np.testing.assert_allclose(np.asarray(mine[n], float), np.asarray(mp[n], float),
                                       rtol=2e-4, atol=1e-5, err_msg=f"k={k} {n}")


@pytest.mark.slow  # three small runs on 2 forced CPU devices in a subprocess
def test_native_sharded_runs_equal_one_device(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT),
           "XLA_FLAGS": os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"}
    proc = subprocess.run([sys.executable, __file__, str(tmp_path)], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]

    def rows(name):
        return [json.loads(x) for x in (tmp_path / name / "metrics.jsonl").read_text().splitlines()]

    for a, b in (("one", "seeds2"), ("envs1", "envs2")):
        ra, rb = rows(a), rows(b)
        assert len(ra) == len(rb) > 0
        for x, y in zip(ra, rb):
            for k in x:
                np.testing.assert_allclose(np.array(x[k], float), np.array(y[k], float), rtol=1e-5,
                                           atol=1e-6, equal_nan=True, err_msg=f"{a}/{b} {k}")
