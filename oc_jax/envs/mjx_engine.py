"""The MJX engine for the Gymnasium v5 tasks: the same task functions (`oc_jax.envs.tasks`) over
`mjx.step` on the same Gymnasium model (`mjx.put_model` of its XML).

`MJXTaskEnv(task)` keeps the `mjx.Data` in `EnvState.inner`. A step sets `ctrl`, runs `frame_skip`
`mjx.step`s, then `mjx.rne_postconstraint` where the task reads `cfrc_ext` (as Gymnasium's
`MujocoEnv` does); the reward's "before" position is the task's `track` of the data before the step,
whose derived quantities are, as in Gymnasium, those of the previous step's last substep. A reset
follows Gymnasium's: qpos = init_qpos + noise, qvel = init_qvel + noise, `mjx.forward`. MJX computes
in float32 (JAX's default), so it agrees with the C engine to float32 accuracy per step, and chaotic
tasks drift apart over longer horizons (docs/benchmarks.md, "Physics engines", gives the agreement
measured by experiments/validate/engines_agree.py; tests/test_tasks.py checks it). A model MJX
cannot run (e.g. Humanoid-v5's PGS solver) raises `EngineUnsupported` when the env is built.
"""

from __future__ import annotations

import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.envs.base import Env, EnvState, RenderSpec, initial_state
from oc_jax.envs.native import reset_noise
from oc_jax.envs.tasks import TASK_SIZES, Task, bound, load_model, render_spec


class EngineUnsupported(ValueError):
    """The engine cannot run this task's model (one line)."""


def put_model(task: Task) -> tuple[Any, Any]:
    """(mujoco.MjModel, mjx.Model) of `task`; EngineUnsupported if MJX lacks a feature it uses."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from mujoco import mjx  # start-up: MJX, mjx physics only
    m = load_model(task)
    try:
        return m, mjx.put_model(m)
    except NotImplementedError as e:
        raise EngineUnsupported(f"env '{task.id}' cannot run on physics: mjx (MJX lacks "
                                f"{str(e).strip().splitlines()[0] or 'a feature of its model'})") from None


class MJXTaskEnv(Env):
    """A Gymnasium v5 task on MJX; actions in [-1, 1] map to the ctrl range (mid + half_range * a)."""

    def __init__(self, task: Task):
        from mujoco import mjx  # start-up: MJX, mjx physics only

        self.mjx = mjx
        self.task = task
        self.m, self.mx = put_model(task)
        self.dt = float(self.m.opt.timestep * task.frame_skip)
        self.observe, self.track, self.reward = bound(task, self.m, jnp)
        lo, hi = self.m.actuator_ctrlrange[:, 0], self.m.actuator_ctrlrange[:, 1]
        self.ctrl_mid = ((hi + lo) / 2).astype(np.float32)
        self.ctrl_half = ((hi - lo) / 2).astype(np.float32)

    def _q(self, d: Any) -> dict[str, jax.Array]:
        return {f: getattr(d, f) for f in self.task.fields}

    def ctrl(self, action: jax.Array) -> jax.Array:
        return jnp.asarray(self.ctrl_mid) + jnp.asarray(self.ctrl_half) * action.astype(jnp.float32)

    def data_from(self, qpos: jax.Array, qvel: jax.Array) -> Any:
        """mjx.Data at (qpos, qvel), forward-computed (Gymnasium's `set_state`)."""
        d = self.mjx.make_data(self.mx)
        d = d.replace(qpos=qpos.astype(d.qpos.dtype), qvel=qvel.astype(d.qvel.dtype))
        return self.mjx.forward(self.mx, d)

    def reset(self, rng: jax.Array) -> EnvState:
        qpos_noise, qvel_noise = reset_noise(self.task, self.m.nq, self.m.nv, rng)
        d = self.data_from(jnp.asarray(self.m.qpos0, jnp.float32) + qpos_noise, qvel_noise)
        return initial_state(d, self.observe(self._q(d)).astype(jnp.float32))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        d0 = state.inner
        before = self.track(self._q(d0))
        ctrl = self.ctrl(action)
        d = d0.replace(ctrl=ctrl.astype(d0.ctrl.dtype))
        d = jax.lax.fori_loop(0, self.task.frame_skip, lambda _, x: self.mjx.step(self.mx, x), d)
        if self.task.rne_post:
            d = self.mjx.rne_postconstraint(self.mx, d)
        q = self._q(d)
        reward, terminated = self.reward(q, before, ctrl, self.dt)
        obs = self.observe(q).astype(jnp.float32)
        return state.replace(inner=d, obs=obs, final_obs=obs, reward=reward.astype(jnp.float32),
                             terminated=terminated, truncated=jnp.zeros((), bool))

    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        """qpos [nq], qvel [nv] of the mjx.Data."""
        return {"qpos": state.inner.qpos, "qvel": state.inner.qvel}

    @property
    def render_spec(self) -> RenderSpec:
        return render_spec(self.task)  # the task's, as on the C engine

    @property
    def observation_size(self) -> int:
        return TASK_SIZES[self.task.id][0]

    @property
    def action_size(self) -> int:
        return int(self.m.nu)
