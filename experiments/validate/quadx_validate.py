"""Validate the JAX QuadX-Waypoints twin (oc_jax/envs/quadx.py) against PyFlyt 0.29.0 itself.

Three checks, each row written to the JSON as soon as it is measured:

* replay (motor noise off in both): a fixed action sequence -- `hover` (an attitude + altitude
  hold recorded while flying PyFlyt), `aggressive` (the same hold with +-2 rad/s sinusoidal rate
  commands on top), `random` (i.i.d. uniform actions) -- is played through PyFlyt and, from the same
  initial state and targets, through the twin; per step we compare positions, attitudes
  (observation quaternion), velocities, rewards and termination/truncation flags;
* distribution (motor noise on, as registered): a fixed random policy over many episodes of each,
  comparing episode length, return and waypoints reached;
* contact (`--contact`): the box-plane contact threshold of pybullet (corner height on the pre-step
  pose at which `getContactPoints` first reports the plane).

    python -m experiments.validate.quadx_validate --seeds 5 \
        --out experiments/results/quadx_validation/quadx_validation.json
    python -m experiments.validate.quadx_validate --distribution 300 --out ...   # ~3 min on a 2-core CPU
    python -m experiments.validate.quadx_validate --contact

tests/test_quadx.py loads this file by path and uses `record_pyflyt` / `replay_twin` / `compare`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from oc_jax.run import folders

ROOT = Path(__file__).resolve().parents[2]

SEQUENCES = ("hover", "aggressive", "random", "waypoints")
# `waypoints` flies these targets (set in PyFlyt after its reset) with a position controller, so
# the reach bonus, the target advance and the all-reached truncation are exercised
WAYPOINTS = np.array([[0.0, 0.0, 1.3], [0.6, 0.0, 1.4], [0.6, 0.6, 1.2], [0.0, 0.5, 1.0]])
HOVER_THRUST = math.sqrt(0.027 * 9.81 / 2.0)  # 4 motors x 0.5 N x throttle^2 = m g


@contextlib.contextmanager
def motor_noise(on: bool):
    """PyFlyt builds new motors on every reset; with on=False they get noise_ratio 0 (the yaml's
    `noise_ratio`), everything else unchanged."""
    from PyFlyt.core.abstractions import motors

    if on:
        yield
        return
    orig = motors.Motors.__init__

    def init(self, *a, **k):
        orig(self, *a, **k)
        self.noise_ratio = self.noise_ratio * 0.0

    motors.Motors.__init__ = init
    try:
        yield
    finally:
        motors.Motors.__init__ = orig


def make_pyflyt():
    """The env exactly as the host adapter builds `pyflyt:QuadX-Waypoints-v4` (oc_jax/envs/host_pool.py)."""
    from oc_jax.envs.host_pool import env_factory

    return env_factory("pyflyt:QuadX-Waypoints-v4")()


def _flatten(env):
    """The FlattenWaypointEnv inside the host adapter's wrapper stack."""
    e = env
    while not hasattr(e, "context_length"):
        e = e.env
    return e


def scale(env, unit: np.ndarray) -> np.ndarray:
    """[-1, 1] -> the Box, as HostVecEnv.scale_action."""
    lo, hi = env.action_space.low, env.action_space.high
    return lo + (np.clip(unit, -1, 1) + 1.0) * 0.5 * (hi - lo)


def euler(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([math.atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z),
                     math.asin(max(-1.0, min(1.0, -2 * (x * z - w * y)))),
                     math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)])


def policy(kind: str, obs: np.ndarray, t: int, rng: np.random.Generator) -> np.ndarray:
    """Unit action [-1, 1]^4 for the recorded sequences (a function of the PyFlyt observation, so the
    sequence is recorded once on PyFlyt and replayed open-loop in the twin)."""
    if kind == "random":
        return rng.uniform(-1.0, 1.0, 4)
    rpy = euler(obs[3:7])
    rot = np.array(_matrix(obs[3:7]))
    vel = rot @ obs[7:10]
    vz, err_z = vel[2], 1.0 - obs[12]
    want = np.zeros(3)
    if kind == "waypoints":  # tilt towards the next target (body-frame delta obs[21:24])
        delta = rot @ obs[21:24]
        acc = 1.5 * delta[:2] - 1.2 * vel[:2]
        want[:2] = np.clip([-acc[1], acc[0]], -0.3, 0.3) * 0.5
        err_z = 1.5 * delta[2]
    rates = -4.0 * (rpy - want) * np.array([1.0, 1.0, 0.5])
    if kind == "aggressive":
        rates = rates + np.array([2.0 * math.sin(t / 4.0), 2.0 * math.cos(t / 5.0), 1.5 * math.sin(t / 7.0)])
    thrust = HOVER_THRUST + 0.25 * err_z - 0.15 * vz
    rates_unit = np.clip(rates / math.pi, -1, 1)
    return np.concatenate([rates_unit, [np.clip(thrust, 0.0, 0.8) / 0.4 - 1.0]])


def _matrix(q):
    x, y, z, w = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def record_pyflyt(kind: str, seed: int, steps: int, noise: bool = False, env=None) -> dict:
    """One episode of PyFlyt (up to `steps` steps) -> {obs [T+1, 27], reward [T], terminated [T],
    truncated [T], actions [T, 4] (unit), targets [4, 3], reached [T]}."""
    own = env is None
    env = make_pyflyt() if own else env
    rng = np.random.default_rng(seed + 1000)
    with motor_noise(noise):
        obs, _ = env.reset(seed=seed)
        if kind == "waypoints":  # same initial state, chosen targets: recompute PyFlyt's state
            env.unwrapped.waypoints.targets = WAYPOINTS.copy()
            env.unwrapped.compute_state()
            obs = _flatten(env).observation(env.unwrapped.state)
        targets = np.array(env.unwrapped.waypoints.targets, np.float64)
        out = {k: [] for k in ("obs", "reward", "terminated", "truncated", "actions", "reached")}
        out["obs"].append(obs)
        for t in range(steps):
            a = policy(kind, obs, t, rng)
            obs, r, term, trunc, info = env.step(scale(env, a))
            for k, v in (("obs", obs), ("reward", r), ("terminated", term), ("truncated", trunc),
                         ("actions", a), ("reached", info.get("num_targets_reached", 0))):
                out[k].append(v)
            if term or trunc:
                break
    if own:
        env.close()
    res = {k: np.asarray(v) for k, v in out.items()}
    res["targets"] = targets
    return res


_TWIN_CACHE: dict = {}


def replay_twin(targets: np.ndarray, actions: np.ndarray, noise: bool = False, length: int = 310) -> dict:
    """The same actions [T, 4] through the twin from the same initial state and targets -> the
    record_pyflyt arrays (one jitted scan over `length` >= T steps, the actions zero-padded, so one
    compile serves every sequence; rows past T are dropped)."""
    import jax
    import jax.numpy as jnp

    from oc_jax.envs.quadx import QuadXWaypoints

    n = len(actions)
    actions = np.concatenate([actions, np.zeros((length - n, 4))]) if n < length else actions
    key = (len(actions), noise)
    if key not in _TWIN_CACHE:
        env = QuadXWaypoints(noise=noise)

        def run(tg, acts, rng):
            s = env.reset_from(tg, rng)

            def f(s, a):
                s2 = env.step(s, a)
                return s2, (s2.obs, s2.reward, s2.terminated, s2.truncated, s2.inner.reached)

            _, ys = jax.lax.scan(f, s, acts)
            return s.obs, ys

        _TWIN_CACHE[key] = jax.jit(run)
    obs0, (obs, rew, term, trunc, reached) = _TWIN_CACHE[key](
        jnp.asarray(targets, jnp.float32), jnp.asarray(actions, jnp.float32), jax.random.PRNGKey(0))
    return {"obs": np.concatenate([np.asarray(obs0)[None], np.asarray(obs)[:n]]),
            "reward": np.asarray(rew)[:n], "terminated": np.asarray(term)[:n],
            "truncated": np.asarray(trunc)[:n], "reached": np.asarray(reached)[:n]}


def compare(ref: dict, twin: dict) -> dict:
    """Per-step errors [T+1] (index t: after t steps) and the first step where the flags differ."""
    o, p = ref["obs"], twin["obs"]
    err = {"pos": np.linalg.norm(o[:, 10:13] - p[:, 10:13], axis=1),
           "quat": np.abs(o[:, 3:7] - p[:, 3:7]).max(axis=1),
           "lin_vel": np.linalg.norm(o[:, 7:10] - p[:, 7:10], axis=1),
           "ang_vel": np.linalg.norm(o[:, 0:3] - p[:, 0:3], axis=1),
           "obs": np.abs(o - p).max(axis=1)}
    n = len(ref["reward"])
    flags_ref = np.stack([ref["terminated"], ref["truncated"]], 1)
    flags_twin = np.stack([twin["terminated"][:n], twin["truncated"][:n]], 1)
    differ = np.flatnonzero((flags_ref != flags_twin).any(1))
    err["reward"] = np.concatenate([[0.0], np.abs(ref["reward"] - twin["reward"][:n])])
    err["first_flag_mismatch"] = int(differ[0]) if len(differ) else -1
    err["steps"] = n
    return err


def at(err: dict, step: int, key: str, before_end: bool = True) -> float | None:
    """Error after `step` steps (None if the episode ended earlier; the terminal step itself is
    excluded with before_end, as the twin has no contact response)."""
    last = err["steps"] - (1 if before_end else 0)
    return float(err[key][step]) if step <= last else None


def replay_row(kind: str, seed: int, steps: int = 310) -> dict:
    ref = record_pyflyt(kind, seed, steps)
    twin = replay_twin(ref["targets"], ref["actions"])
    e = compare(ref, twin)
    end = e["steps"] - 1  # the last step before the episode's end
    row = {"sequence": kind, "seed": seed, "steps": e["steps"],
           "pyflyt_end": "terminated" if ref["terminated"][-1] else
           ("truncated" if ref["truncated"][-1] else "running"),
           "first_flag_mismatch": e["first_flag_mismatch"],
           "reward_err_max_before_end": float(e["reward"][:end + 1].max()),
           "reward_err_terminal": float(e["reward"][-1]),
           "return_pyflyt": float(ref["reward"].sum()), "return_twin": float(twin["reward"].sum()),
           "reached_pyflyt": int(ref["reached"][-1]), "reached_twin": int(twin["reached"][-1])}
    for key in ("pos", "quat", "lin_vel", "ang_vel"):
        row[f"{key}_err_1s"] = at(e, 30, key)
        row[f"{key}_err_5s"] = at(e, 150, key)
        row[f"{key}_err_max_before_end"] = float(e[key][:end + 1].max())
    return row


def distribution(episodes: int, seed: int = 0) -> dict:
    """Noise on: a uniform random policy (unit actions i.i.d. U[-1, 1]) for `episodes` episodes in
    each -> mean and 95 % interval of length, return, waypoints reached."""
    import jax
    import jax.numpy as jnp

    from oc_jax.envs.quadx import QuadXWaypoints

    env = make_pyflyt()
    rng = np.random.default_rng(seed)
    py = {"length": [], "return": [], "reached": []}
    t0 = time.time()
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed * 100000 + ep)
        ret, n, reached = 0.0, 0, 0
        while True:
            obs, r, term, trunc, info = env.step(scale(env, rng.uniform(-1, 1, 4)))
            ret, n = ret + r, n + 1
            reached = info.get("num_targets_reached", reached)
            if term or trunc:
                break
        for k, v in (("length", n), ("return", ret), ("reached", reached)):
            py[k].append(v)
    env.close()
    py_s = time.time() - t0
    twin = QuadXWaypoints(noise=True)
    max_t = 310

    def episode(key):
        k_reset, k_act = jax.random.split(key)
        s = twin.reset(k_reset)

        def f(carry, k):
            s, done, ret, n = carry
            s2 = twin.step(s, jax.random.uniform(k, (4,), minval=-1.0, maxval=1.0))
            live = ~done
            return (s2, done | s2.done, ret + jnp.where(live, s2.reward, 0.0),
                    n + live.astype(jnp.int32)), s2.inner.reached * live

        (s, _, ret, n), reached = jax.lax.scan(f, (s, jnp.zeros((), bool), 0.0, 0),
                                               jax.random.split(k_act, max_t))
        return n, ret, reached.max()

    n, ret, reached = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    tw = {"length": np.asarray(n), "return": np.asarray(ret), "reached": np.asarray(reached)}

    def stats(x):
        x = np.asarray(x, np.float64)
        half = 1.96 * x.std(ddof=1) / math.sqrt(len(x))
        return {"mean": float(x.mean()), "ci95": [float(x.mean() - half), float(x.mean() + half)],
                "std": float(x.std(ddof=1))}

    return {"check": "distribution", "episodes": episodes, "policy": "uniform random",
            "pyflyt_seconds": round(py_s, 1),
            "pyflyt": {k: stats(v) for k, v in py.items()}, "twin": {k: stats(v) for k, v in tw.items()}}


def contact_threshold() -> dict:
    """Place the box at corner heights around 0 (upright and tilted 0.3 rad), step pybullet once,
    read getContactPoints."""
    env = make_pyflyt().unwrapped
    env.reset(seed=0)
    av, d = env.env, env.env.drones[0]
    rows = []
    for tilt in (0.0, 0.3):
        for zmin in np.linspace(-0.001, 0.004, 11):
            orn = av.getQuaternionFromEuler([tilt, 0.0, 0.0])
            rot = np.array(av.getMatrixFromQuaternion(orn)).reshape(3, 3)
            z = zmin + np.abs(rot[2]) @ [0.045, 0.045, 0.01]
            av.resetBasePositionAndOrientation(d.Id, [0, 0, z], orn)
            av.resetBaseVelocity(d.Id, [0, 0, 0], [0, 0, 0])
            av.stepSimulation()
            rows.append({"tilt": tilt, "corner_z": round(float(zmin), 5),
                         "contact": len(av.getContactPoints()) > 0})
    env.close()
    return {"check": "contact", "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="replay episodes per sequence")
    ap.add_argument("--distribution", type=int, default=0, metavar="EPISODES",
                    help="also the noise-on distribution check with this many episodes each")
    ap.add_argument("--contact", action="store_true", help="only the contact-threshold check")
    ap.add_argument("--out", help="JSON file (rows appended as measured)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else None
    rows: list[dict] = []

    def emit(row):
        rows.append(row)
        print(json.dumps(row))
        if out:
            out.parent.mkdir(parents=True, exist_ok=True)
            folders.write_text(out, json.dumps({"rows": rows}, indent=1) + "\n")

    if args.contact:
        emit(contact_threshold())
        return 0
    for kind in SEQUENCES:
        for seed in range(args.seeds):
            emit({"check": "replay", **replay_row(kind, seed)})
    if args.distribution:
        emit(distribution(args.distribution))
    return 0


if __name__ == "__main__":  # inside the error boundary: signals, one line per failure
    from oc_jax.boundary import run_main

    sys.exit(run_main(main, "quadx_validate"))
