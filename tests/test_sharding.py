"""Sharding over a (seed, env) mesh: the sharded runs equal the unsharded ones, layouts and errors.

The equivalence checks need several devices, so they run in one subprocess with
XLA_FLAGS=--xla_force_host_platform_device_count=4 (plus the flag oc_jax/__init__.py appends): this
file doubles as that worker (`python tests/test_sharding.py WORKDIR`). In it, one 4-seed sweep runs
on 1 device and on 4 devices (seed axis 4), and one seed runs with its 8 envs over 4 devices (env
axis 4); the test process then compares their metrics and final parameters.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oc_jax.core.config import ConfigError, load
from oc_jax.run.sharding import ShardingError, layout

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("sharding")  # one worker: the module's sweep fixture runs once
SMALL = dict(env="probe_counter", num_envs=8, horizon=64, num_minibatches=4, total_steps=64 * 4,
             iters_per_chunk=2, episode_length=10, hidden_sizes=(8,), update_epochs=2,
             checkpoint_every=0)  # 4 updates in 2 chunks; each update 2 epochs x 4 minibatches of 16


def _worker(work: Path) -> None:
    import jax

    jax.config.update("jax_default_matmul_precision", "highest")  # as tests/conftest.py
    from oc_jax.cli import main
    from oc_jax.core.config import Config
    from oc_jax.core.train import make_train, seed_keys
    from oc_jax.run import drivers, runner, sharding

    assert jax.device_count() == 4, jax.devices()
    cfg = Config(**SMALL, num_seeds=4)
    runs = {"one": cfg.replace(devices=1), "seeds4": cfg.replace(devices=4),
            "envs4": cfg.replace(num_seeds=1, devices=4)}
    result = {}
    for name, c in runs.items():
        summary = runner.run(c, work / name, progress=False)
        mesh = sharding.make_mesh(c.num_seeds, c.num_envs, c.devices)
        sharded = sharding.shard_trainer(make_train(c), mesh)
        target = sharded.abstract(seed_keys(c.seed, c.num_seeds), c.hparams())  # with shardings
        shardings = sharded.shardings(target)
        state, _ = drivers.restore_device(work / name, target)
        placed = [x.sharding.is_equivalent_to(s, x.ndim) for x, s in
                  zip(jax.tree.leaves(state), jax.tree.leaves(shardings)) if x.size]
        np.savez(work / f"{name}_params.npz", *[np.asarray(x) for x in jax.tree.leaves(state.params)])
        result[name] = {"mesh": summary["mesh"], "restored_on_mesh": all(placed),
                        "env_state_spec": str(state.actor.option.sharding.spec)}
    # indivisible sizes: one line on stderr, exit status 2, no run folder
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["train", "--no-progress", "--out", str(work / "bad"), "--seeds", "3", "--devices", "4",
                   "--set", "env=probe_counter", "num_envs=6", "horizon=60", "num_minibatches=2"])
    result["bad"] = {"rc": rc, "stderr": err.getvalue(), "made_dir": (work / "bad").exists()}
    (work / "result.json").write_text(json.dumps(result))


@pytest.fixture(scope="module")
def sharded_runs(tmp_path_factory):
    work = tmp_path_factory.mktemp("sharding")
    env = {**os.environ, "PYTHONPATH": str(ROOT),
           "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
                         # LLVM -O0 halves compile time; partitioning (the thing tested) is HLO-level
                         " --xla_backend_optimization_level=0")}
    proc = subprocess.run([sys.executable, __file__, str(work)], env=env, cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return work, json.loads((work / "result.json").read_text())


def _rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _assert_rows_close(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b) > 0
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys() and ra["seed"] == rb["seed"]
        for k in ra:
            x = np.array(ra[k], dtype=float)  # None (no episode ended) -> nan, equal_nan below
            y = np.array(rb[k], dtype=float)
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6, equal_nan=True, err_msg=k)


def _params(path: Path) -> list[np.ndarray]:
    with np.load(path) as f:
        return [f[f"arr_{i}"] for i in range(len(f.files))]


def test_seed_sharded_sweep_equals_one_device(sharded_runs):
    work, res = sharded_runs
    assert res["one"]["mesh"] == {"seed": 1, "env": 1} and res["seeds4"]["mesh"] == {"seed": 4, "env": 1}
    _assert_rows_close(_rows(work / "seeds4"), _rows(work / "one"))
    for x, y in zip(_params(work / "seeds4_params.npz"), _params(work / "one_params.npz")):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)


def test_env_sharded_run_equals_unsharded(sharded_runs):
    """One seed, 8 envs over 4 devices (data parallel, GSPMD-averaged gradients, the same global
    minibatch permutation) == the same seed unsharded (seed 0 of the 1-device sweep)."""
    work, res = sharded_runs
    assert res["envs4"]["mesh"] == {"seed": 1, "env": 4}
    assert res["envs4"]["env_state_spec"] == "P('seed', 'env')"
    one = [r for r in _rows(work / "one") if r["seed"] == 0]
    _assert_rows_close(_rows(work / "envs4"), one)
    ref = _params(work / "one_params.npz")
    got = _params(work / "envs4_params.npz")
    assert len(got) == len(ref)
    for x, y in zip(got, ref):
        assert x.shape == (1,) + y.shape[1:]
        np.testing.assert_allclose(x[0], y[0], rtol=1e-5, atol=1e-6)


def test_checkpoint_restores_onto_the_mesh(sharded_runs):
    _, res = sharded_runs
    assert all(res[k]["restored_on_mesh"] for k in ("one", "seeds4", "envs4"))


def test_indivisible_sizes_fail_with_one_line(sharded_runs):
    _, res = sharded_runs
    bad = res["bad"]
    assert bad["rc"] == 2 and not bad["made_dir"]
    assert bad["stderr"].count("\n") == 1 and "devices in [1, 2, 3]" in bad["stderr"]


def test_layout_puts_seeds_first_then_envs():
    assert layout(1, 5, 3) == (1, 1)
    assert layout(4, 8, 1) == (4, 1)
    assert layout(4, 1, 8) == (1, 4)
    assert layout(4, 6, 2) == (2, 2)
    assert layout(8, 2, 4) == (2, 4)
    with pytest.raises(ShardingError, match=r"num_envs is not a multiple of 4.*devices in \[1, 2, 3\]"):
        layout(4, 3, 6)
    with pytest.raises(ShardingError, match=r"num_seeds a multiple of 8, or num_envs a multiple of 8"):
        layout(8, 1, 4)


def test_devices_config_key():
    assert load(None, {"devices": "all"}).devices == "all"
    assert load(None, {"devices": 2}).devices == 2 and load(None, {"devices": "2"}).devices == 2
    for bad in ("some", 0, True):
        with pytest.raises(ConfigError, match=r"config field 'devices': must be 'all' \(every device\) or an "
                                              r"integer in \[1, 2147483647\]"):
            load(None, {"devices": bad})


def test_learner_constrains_minibatches_to_the_env_axis():
    """The hook that makes the update data parallel: under a mesh with an env axis the minibatches
    carry a sharding constraint; without one (plain jit) the program has none."""
    import jax
    from jax.sharding import AbstractMesh, AxisType

    from oc_jax.core.config import Config
    from oc_jax.core.train import make_train, seed_keys

    cfg = Config(**SMALL)
    tr = make_train(cfg)
    state = jax.eval_shape(tr.init, seed_keys(0, 1)[0], cfg.hparams())
    plain = str(jax.make_jaxpr(tr.iteration)(state, cfg.hparams()))
    mesh = AbstractMesh((1, 4), ("seed", "env"), axis_types=(AxisType.Auto,) * 2)
    with jax.sharding.use_abstract_mesh(mesh):
        meshed = str(jax.make_jaxpr(tr.iteration)(state, cfg.hparams()))
    assert "sharding_constraint" not in plain
    assert "sharding_constraint" in meshed and "'env'" in meshed


def test_state_shardings_split_per_env_leaves_only():
    import jax
    from jax.sharding import Mesh

    from oc_jax.core.config import Config
    from oc_jax.core.train import make_train, seed_keys
    from oc_jax.run.sharding import state_shardings

    cfg = Config(**{**SMALL, "num_envs": 4, "horizon": 64})
    tr = make_train(cfg)
    state = jax.eval_shape(jax.vmap(tr.init, in_axes=(0, None)), seed_keys(0, 2), cfg.hparams())
    mesh = Mesh(np.array(jax.devices()[:1]).reshape(1, 1), ("seed", "env"))
    specs = state_shardings(mesh, state, cfg.num_envs)
    split = {jax.tree_util.keystr(k): tuple(s.spec) for k, s in jax.tree_util.tree_leaves_with_path(specs)}
    assert split[".actor.option"] == ("seed", "env") and split[".actor.env_state.obs"] == ("seed", "env")
    assert split[".actor.norm.discounted_return"] == ("seed", "env")
    assert all(v == ("seed",) for k, v in split.items() if ".actor.norm.obs" in k)  # [B, D] statistics
    assert all(v == ("seed",) for k, v in split.items() if not k.startswith(".actor"))


def test_more_devices_than_exist_is_an_error():
    import jax

    from oc_jax.run.sharding import make_mesh

    n = jax.device_count()
    with pytest.raises(ShardingError, match=f"{n + 1} requested but only {n} "):
        make_mesh(1, 8, n + 1)


@pytest.mark.slow
def test_two_processes_env_axis_across_processes(tmp_path):
    """Multi-host path on one machine: 2 processes (jax.distributed, gloo CPU collectives), one
    device each, one seed whose envs are split across the processes. Process 0 alone writes the
    metrics; every process writes its log; the metrics equal a 1-device run's to float rounding."""
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    args = ["--no-progress", "--seeds", "1", "--set", "env=probe_counter", "num_envs=8", "horizon=64",
            "num_minibatches=4", "total_steps=256", "iters_per_chunk=2", "episode_length=10",
            "hidden_sizes=[8]", "update_epochs=2"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    procs = [subprocess.Popen([sys.executable, "-m", "oc_jax", "train", "--distributed", "--out",
                               str(tmp_path / "mp"), *args], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True,
                              env={**env, "JAX_COORDINATOR_ADDRESS": f"localhost:{port}",
                                   "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": str(i)})
             for i in range(2)]
    ref = subprocess.run([sys.executable, "-m", "oc_jax", "train", "--out", str(tmp_path / "ref"), *args],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    outs = [p.communicate(timeout=900)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0] and ref.returncode == 0, outs[0][-2000:] + outs[1][-2000:]
    assert "mesh {'seed': 1, 'env': 2}" in outs[0] and "process 1 done" in outs[1]
    assert sorted(p.name for p in (tmp_path / "mp" / "logs").iterdir()) == ["process_0.log", "process_1.log"]
    assert json.loads((tmp_path / "mp" / "summary.json").read_text())["processes"] == 2
    _assert_rows_close(_rows(tmp_path / "mp"), _rows(tmp_path / "ref"))


if __name__ == "__main__":
    from oc_jax.quiet import configure_runtime

    configure_runtime()  # appends its XLA:CPU flag to XLA_FLAGS, keeping the device count

    _worker(Path(sys.argv[1]))
