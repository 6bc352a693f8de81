"""Both drivers (oc_jax/run/drivers.py) through the one host loop: chunks, checkpoints in the
driver's unit, stop and resume. Probe env on device, a toy gymnasium env on the host (tiny nets)."""

import json
from functools import partial

from host_toy_envs import Walk

from oc_jax.core.config import Config
from oc_jax.envs.host_pool import HostVecEnv
from oc_jax.run import checkpoint, loop
from oc_jax.run.drivers import DeviceDriver, HostDriver, make_driver

DEVICE = Config(env="probe_counter", num_envs=4, horizon=32, total_steps=32 * 4, iters_per_chunk=2,
                num_minibatches=4, update_epochs=1, hidden_sizes=(8,), episode_length=10, num_seeds=2)
HOST = Config(env="probe_constant", num_envs=2, horizon=16, total_steps=16 * 4, iters_per_chunk=2,
              num_minibatches=4, update_epochs=1, hidden_sizes=(8,), checkpoint_every=0)


def _rows(d):
    return [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]


def test_make_driver_picks_the_host_driver_for_host_envs():
    assert isinstance(make_driver(DEVICE), DeviceDriver)
    assert isinstance(make_driver(Config(env="gym:Pendulum-v1")), HostDriver)


def test_device_driver_stops_checkpoints_chunks_and_resumes_through_the_loop(tmp_path):
    out = tmp_path / "dev"
    part = loop.train(DeviceDriver(DEVICE), out, progress=False, stop_after=1)
    assert part["interrupted"] == 0 and checkpoint.latest(out) == 1  # step = chunks (2 updates)
    rows = _rows(out)
    assert [(r["seed"], r["env_steps"]) for r in rows] == [(0, 32), (0, 64), (1, 32), (1, 64)]
    s = loop.train(DeviceDriver(DEVICE), out, progress=False, resume=True)
    assert s["resumed_from_chunk"] == 1 and s["env_steps_per_seed"] == 128 and s["devices"] == 1
    assert checkpoint.latest(out) == 2 and len(_rows(out)) == 2 * 4


def test_host_driver_stops_checkpoints_updates_and_resumes_bit_identically(tmp_path):
    def driver():
        return HostDriver(HOST, env=HostVecEnv("toy", HOST.num_envs, make=partial(Walk, 5)))

    loop.train(driver(), tmp_path / "a", progress=False)
    part = loop.train(driver(), tmp_path / "b", progress=False, stop_after=1)
    assert part["interrupted"] == 0 and checkpoint.latest(tmp_path / "b") == 2  # step = updates
    s = loop.train(driver(), tmp_path / "b", progress=False, resume=True)
    assert s["resumed_from_update"] == 2 and s["host"]["num_envs"] == 2
    assert [r["env_steps"] for r in _rows(tmp_path / "b")] == [16, 32, 48, 64]
    assert (tmp_path / "a/metrics.jsonl").read_bytes() == (tmp_path / "b/metrics.jsonl").read_bytes()


def test_programs_trace_one_at_a_time_and_compile_side_by_side():
    """compile_program traces under sharding.TRACE_LOCK (flax builds module classes while tracing,
    which two threads must not do at once): while the lock is held elsewhere no compile gets past
    its trace, and two compiles started together (each also compiling its init in a second thread)
    both finish."""
    import threading

    from oc_jax.core.train import seed_keys
    from oc_jax.run import sharding
    from oc_jax.run.drivers import compile_program

    cfg = DEVICE.replace(num_seeds=1, num_options=3)
    keys, hp = seed_keys(0, 1), cfg.hparams()
    compile_program(cfg, keys, hp)  # warms the suite's compilation cache: the threads below trace
    programs, errors = [], []       # (what races) and take the compiled programs from the cache

    def one():
        try:
            programs.append(compile_program(cfg, keys, hp))
        except Exception as e:  # noqa: BLE001  (reported below)
            errors.append(e)

    threads = [threading.Thread(target=one) for _ in range(2)]
    with sharding.TRACE_LOCK:
        for t in threads:
            t.start()
        threads[0].join(2.0)
        assert not programs and all(t.is_alive() for t in threads)  # each waits for the lock
    for t in threads:
        t.join(600)
    assert not errors and len(programs) == 2, errors
