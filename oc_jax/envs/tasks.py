"""Gymnasium's v5 MuJoCo tasks as pure functions of physics quantities, shared by both engines.

A `Task` says which model file it runs on (Gymnasium's own XML, loaded by path from the installed
`gymnasium/envs/mujoco/assets/`), its frame skip, reset noise, and three functions that follow
`gymnasium/envs/mujoco/<task>_v5.py` with Gymnasium's default arguments:

* `observe(q)`                      -- the observation `_get_obs()`;
* `track(q)`                        -- the position whose change over `dt` is the forward velocity
                                       (`qpos[0]`, the main body's `xpos[:2]`, the mass centre);
* `reward(q, before, ctrl, dt)`     -- (reward, terminated) of `step()`: reward terms and the
                                       unhealthy termination, `before` the `track` of the previous
                                       physics state (Gymnasium reads it from the persistent MjData
                                       before stepping, so derived quantities are the last substep's).

`q` is a dict of MuJoCo data fields (`qpos` [..., nq], `qvel` [..., nv], and the ones in
`Task.reads`: `cfrc_ext` [..., nbody, 6], `xpos`/`xipos` [..., nbody, 3], `cinert` [..., nbody, 10],
`cvel` [..., nbody, 6], `qfrc_actuator` [..., nv]), with any leading batch dims; the functions take
the array module `xp` (numpy, float64, in the C engine's callback -- Gymnasium's own arithmetic -- or
jax.numpy, float32, in the MJX engine). `ctrl` is the actuator input in the model's ctrl range; the
engines map the agent's action a in [-1, 1] to it as mid + half_range * a (exact for a [-1, 1] range).
Gymnasium's v5 episodes are 1000 steps (`TimeLimit`); no task here truncates by itself.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from oc_jax.envs.base import RenderSpec

Q = dict[str, Any]

# Data fields every task reads (the rest are listed per task in `Task.reads`).
BASE_FIELDS = ("qpos", "qvel")


@dataclasses.dataclass(frozen=True)
class Task:
    """One Gymnasium v5 MuJoCo task (defaults of its `__init__`); see the module docstring."""

    id: str  # gymnasium id, also the registered env name
    xml: str  # model file under gymnasium's mujoco assets
    frame_skip: int
    noise_scale: float  # reset_noise_scale
    qvel_noise: str  # "uniform": U(-s, s); "normal": s * N(0, 1)
    observe: Callable[..., Any]
    track: Callable[..., Any]
    reward: Callable[..., tuple[Any, Any]]
    reads: tuple[str, ...] = ()  # data fields beyond qpos / qvel
    track_size: int = 1
    rne_post: bool = False  # gymnasium's mj_rnePostConstraint after mj_step matters (cfrc_ext read)
    consts: tuple[tuple[str, Any], ...] = ()  # model constants a function reads (set by `bind`)
    # what evaluation shows of it (`render_spec`, the same on both engines): the camera, the named
    # quantities of trace.csv (name, field, index) and the two the option timeline plots
    camera: tuple[tuple[str, Any], ...] = ()
    quantities: tuple[tuple[str, str, int], ...] = ()
    panels: tuple[str, ...] = ()

    @property
    def fields(self) -> tuple[str, ...]:
        return BASE_FIELDS + self.reads


def assets_dir() -> str:
    """Gymnasium's MuJoCo model folder (`gymnasium/envs/mujoco/assets`) of the installed gymnasium."""
    spec = importlib.util.find_spec("gymnasium")
    if spec is None or spec.origin is None:
        return ""
    return os.path.join(os.path.dirname(spec.origin), "envs", "mujoco", "assets")


def model_path(task: Task) -> str:
    return os.path.join(assets_dir(), task.xml)


class ModelError(ValueError):
    """A task's model file is missing or MuJoCo cannot load it (one line)."""


def load_model(task: Task):
    """The compiled `mujoco.MjModel` of `task` from gymnasium's XML (ModelError if unreadable)."""
    import mujoco  # start-up: MuJoCo, when a model loads

    path = model_path(task)
    if not os.path.isfile(path):  # (MuJoCo itself prints a stray warning for a folder)
        why = "no such file" if not os.path.exists(path) else "not a regular file"
        raise ModelError(f"env '{task.id}': cannot load its model '{path}': {why}")
    try:
        return mujoco.MjModel.from_xml_path(path)
    except (ValueError, OSError) as e:  # mujoco raises ValueError for unreadable / invalid XML
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ModelError(f"env '{task.id}': cannot load its model '{path}': {msg}") from None


# --- shared pieces ---------------------------------------------------------------------------------
def _sq_sum(x: Any, xp: Any) -> Any:
    return xp.sum(x * x, axis=-1)


def _obs_skip(q: Q, xp: Any, skip: int, clip_vel: float | None = None) -> Any:
    """concat(qpos[skip:], qvel), qvel clipped to +-clip_vel if given (`_get_obs` of the 2-D walkers)."""
    vel = q["qvel"] if clip_vel is None else xp.clip(q["qvel"], -clip_vel, clip_vel)
    return xp.concatenate([q["qpos"][..., skip:], vel], axis=-1)


def _flat_rows(x: Any) -> Any:
    """[..., nbody, k] -> [..., (nbody - 1) * k], dropping the world body (`x[1:].flatten()`)."""
    x = x[..., 1:, :]
    return x.reshape(x.shape[:-2] + (-1,))


def _x0(q: Q, xp: Any) -> Any:
    return q["qpos"][..., 0:1]


# --- InvertedPendulum-v5 -----------------------------------------------------------------------------
def _pendulum_obs(q: Q, xp: Any) -> Any:
    return xp.concatenate([q["qpos"], q["qvel"]], axis=-1)


def _pendulum_reward(q: Q, before: Any, ctrl: Any, dt: float, xp: Any) -> tuple[Any, Any]:
    obs = _pendulum_obs(q, xp)
    terminated = ~xp.all(xp.isfinite(obs), axis=-1) | (xp.abs(obs[..., 1]) > 0.2)
    return xp.where(terminated, 0.0, 1.0), terminated


# --- Walker2d-v5 / Hopper-v5 / HalfCheetah-v5 -----------------------------------------------------------
def _walker_obs(q: Q, xp: Any) -> Any:
    return _obs_skip(q, xp, 1, 10.0)


def _forward(q: Q, before: Any, dt: float, weight: float = 1.0) -> Any:
    return weight * (q["qpos"][..., 0] - before[..., 0]) / dt


def _walker_reward(q: Q, before: Any, ctrl: Any, dt: float, xp: Any) -> tuple[Any, Any]:
    z, angle = q["qpos"][..., 1], q["qpos"][..., 2]
    healthy = (0.8 < z) & (z < 2.0) & (-1.0 < angle) & (angle < 1.0)
    reward = _forward(q, before, dt) + xp.where(healthy, 1.0, 0.0) - 1e-3 * _sq_sum(ctrl, xp)
    return reward, ~healthy


def _hopper_reward(q: Q, before: Any, ctrl: Any, dt: float, xp: Any) -> tuple[Any, Any]:
    z, angle = q["qpos"][..., 1], q["qpos"][..., 2]
    state = xp.concatenate([q["qpos"], q["qvel"]], axis=-1)[..., 2:]
    healthy = (xp.all((-100.0 < state) & (state < 100.0), axis=-1) & (0.7 < z) & (z < np.inf)
               & (-0.2 < angle) & (angle < 0.2))
    reward = _forward(q, before, dt) + xp.where(healthy, 1.0, 0.0) - 1e-3 * _sq_sum(ctrl, xp)
    return reward, ~healthy


def _cheetah_obs(q: Q, xp: Any) -> Any:
    return _obs_skip(q, xp, 1)


def _cheetah_reward(q: Q, before: Any, ctrl: Any, dt: float, xp: Any) -> tuple[Any, Any]:
    reward = _forward(q, before, dt) - 0.1 * _sq_sum(ctrl, xp)
    return reward, xp.zeros(reward.shape, bool)


# --- Ant-v5 ------------------------------------------------------------------------------------------
def _ant_contact(q: Q, xp: Any) -> Any:
    return xp.clip(q["cfrc_ext"], -1.0, 1.0)  # contact_force_range (-1, 1)


def _ant_obs(q: Q, xp: Any) -> Any:
    return xp.concatenate([_obs_skip(q, xp, 2), _flat_rows(_ant_contact(q, xp))], axis=-1)


def _ant_track(q: Q, xp: Any) -> Any:
    return q["xpos"][..., 1, :2]  # main_body 1 (torso)


def _ant_reward(q: Q, before: Any, ctrl: Any, dt: float, xp: Any) -> tuple[Any, Any]:
    state = xp.concatenate([q["qpos"], q["qvel"]], axis=-1)
    z = state[..., 2]
    healthy = xp.all(xp.isfinite(state), axis=-1) & (0.2 <= z) & (z <= 1.0)
    x_velocity = (_ant_track(q, xp)[..., 0] - before[..., 0]) / dt
    contact = _ant_contact(q, xp)
    contact_cost = 5e-4 * xp.sum(contact * contact, axis=(-2, -1))
    reward = x_velocity + xp.where(healthy, 1.0, 0.0) - (0.5 * _sq_sum(ctrl, xp) + contact_cost)
    return reward, ~healthy


# --- Humanoid-v5 ----------------------------------------------------------------------------------------
def _humanoid_obs(q: Q, xp: Any) -> Any:
    return xp.concatenate([_obs_skip(q, xp, 2), _flat_rows(q["cinert"]), _flat_rows(q["cvel"]),
                           q["qfrc_actuator"][..., 6:], _flat_rows(q["cfrc_ext"])], axis=-1)


def _humanoid_track(q: Q, xp: Any, body_mass: Any = None) -> Any:
    """`mass_center`: sum_b m_b xipos_b / sum_b m_b, its x and y."""
    num = xp.sum(body_mass[:, None] * q["xipos"], axis=-2)
    return (num / xp.sum(body_mass))[..., 0:2]


def _humanoid_reward(q: Q, before: Any, ctrl: Any, dt: float, xp: Any,
                     body_mass: Any = None) -> tuple[Any, Any]:
    z = q["qpos"][..., 2]
    healthy = (1.0 < z) & (z < 2.0)
    x_velocity = (_humanoid_track(q, xp, body_mass)[..., 0] - before[..., 0]) / dt
    f = q["cfrc_ext"]
    contact_cost = xp.minimum(5e-7 * xp.sum(f * f, axis=(-2, -1)), 10.0)
    reward = (1.25 * x_velocity + xp.where(healthy, 5.0, 0.0)
              - (0.1 * _sq_sum(ctrl, xp) + contact_cost))
    return reward, ~healthy


# --- what evaluation shows ---------------------------------------------------------------------------
_PENDULUM_CAMERA = (("lookat", (0.0, 0.0, 0.2)), ("distance", 2.4), ("elevation", -10.0),
                    ("azimuth", 90.0))


def _tracking(distance: float) -> tuple[tuple[str, Any], ...]:
    """A camera tracking the main body (body 1) from the side."""
    return (("track_body", 1), ("distance", distance), ("elevation", -18.0), ("azimuth", 90.0))


# 2-D walkers: qpos = (rootx, rootz, rooty, joints...); the root's z is the torso's world height
_PLANAR = (("torso_x", "qpos", 0), ("torso_height", "qpos", 1), ("torso_angle", "qpos", 2),
           ("forward_velocity", "qvel", 0))
# free-joint bodies: qpos = (x, y, z, quaternion, joints...)
_FREE = (("torso_x", "qpos", 0), ("torso_y", "qpos", 1), ("torso_height", "qpos", 2),
         ("forward_velocity", "qvel", 0))
_WALK_PANELS = ("torso_height", "forward_velocity")

TASKS: dict[str, Task] = {t.id: t for t in (
    Task("InvertedPendulum-v5", "inverted_pendulum.xml", 2, 0.01, "uniform", _pendulum_obs,
         _x0, _pendulum_reward, camera=_PENDULUM_CAMERA,
         quantities=(("cart_position", "qpos", 0), ("pole_angle", "qpos", 1)),
         panels=("pole_angle", "cart_position")),
    Task("Walker2d-v5", "walker2d_v5.xml", 4, 5e-3, "uniform", _walker_obs, _x0, _walker_reward,
         camera=_tracking(4.0), quantities=_PLANAR, panels=_WALK_PANELS),
    Task("Hopper-v5", "hopper.xml", 4, 5e-3, "uniform", _walker_obs, _x0, _hopper_reward,
         camera=_tracking(4.0), quantities=_PLANAR, panels=_WALK_PANELS),
    Task("HalfCheetah-v5", "half_cheetah.xml", 5, 0.1, "normal", _cheetah_obs, _x0, _cheetah_reward,
         camera=_tracking(5.0), quantities=_PLANAR, panels=("torso_angle", "forward_velocity")),
    Task("Ant-v5", "ant.xml", 5, 0.1, "normal", _ant_obs, _ant_track, _ant_reward,
         reads=("cfrc_ext", "xpos"), track_size=2, rne_post=True, camera=_tracking(6.0),
         quantities=_FREE, panels=_WALK_PANELS),
    Task("Humanoid-v5", "humanoid.xml", 5, 0.01, "uniform", _humanoid_obs, _humanoid_track,
         _humanoid_reward, reads=("cfrc_ext", "xipos", "cinert", "cvel", "qfrc_actuator"),
         track_size=2, rne_post=True, consts=(("body_mass", None),), camera=_tracking(5.0),
         quantities=_FREE, panels=_WALK_PANELS),
)}


def render_spec(task: Task) -> RenderSpec:
    """What evaluation shows of `task`, on either engine: frames of its Gymnasium model (loaded when
    drawn) at the recorded qpos, its camera, its named quantities."""
    def model() -> tuple[Any, float]:
        m = load_model(task)
        return m, float(m.opt.timestep * task.frame_skip)

    return RenderSpec("mujoco", model, task.camera, task.quantities, task.panels)

# (observation size, action size) of each task, as data so that listing envs loads no model;
# tests/test_tasks.py checks them against the models.
TASK_SIZES: dict[str, tuple[int, int]] = {
    "InvertedPendulum-v5": (4, 1), "Walker2d-v5": (17, 6), "Hopper-v5": (11, 3),
    "HalfCheetah-v5": (17, 6), "Ant-v5": (105, 8), "Humanoid-v5": (348, 17),
}


def bound(task: Task, model: Any, xp: Any) -> tuple[Callable, Callable, Callable]:
    """(observe(q), track(q), reward(q, before, ctrl, dt)) of `task` with `xp` and the model
    constants it reads (e.g. Humanoid's body masses) bound in."""
    kw = {}
    for name, _ in task.consts:
        kw[name] = xp.asarray(np.asarray(getattr(model, name)))

    def observe(q: Q) -> Any:
        return task.observe(q, xp)

    def track(q: Q) -> Any:
        return task.track(q, xp, **kw)

    def reward(q: Q, before: Any, ctrl: Any, dt: float) -> tuple[Any, Any]:
        return task.reward(q, before, ctrl, dt, xp, **kw)

    return observe, track, reward
