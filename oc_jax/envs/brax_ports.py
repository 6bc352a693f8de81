"""brax's MuJoCo ports on the MJX backend (`backend="mjx"` passed explicitly: brax defaults to
`generalized`), adapted to `EnvState`; `BRAX_ENVS` lists the ones that run there.

brax's ports behave like gymnasium's *v4* envs (e.g. reward on the terminal step, Euler integrator,
v4 foot friction), not v5. Actions are in [-1, 1]; brax rescales them to the actuators' control
range. brax reports termination through `done` (hopper, walker2d, ant, humanoid: unhealthy;
inverted_pendulum / inverted_double_pendulum: the pole fell; halfcheetah, humanoidstandup, reacher,
pusher: never); time limits are added by our `TimeLimit` wrapper, so a brax step is never a
truncation. brax's `swimmer` is not here: brax builds it for its `generalized`/`spring`/`positional`
backends only (`get_environment("swimmer", backend="mjx")` raises "Unsupported backend: mjx").
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp

from oc_jax.envs.base import Env, EnvState, RenderSpec, initial_state

# name -> (observation size, action size) of brax's default construction on MJX. Kept as data so
# that listing the envs needs no MJX reset (brax's `observation_size` runs one, eagerly); checked
# against a jitted reset of every env in tests/test_envs.py.
BRAX_ENVS: dict[str, tuple[int, int]] = {
    "inverted_pendulum": (4, 1),
    "inverted_double_pendulum": (8, 1),
    "hopper": (11, 3),
    "walker2d": (17, 6),
    "halfcheetah": (17, 6),
    "ant": (27, 8),
    "humanoid": (244, 17),
    "humanoidstandup": (244, 17),
    "reacher": (11, 2),
    "pusher": (23, 7),
}

# What evaluation shows of a port beyond its model (`render_spec`): camera and named quantities.
# walker2d: torso_height is the torso body's world z (brax's healthy range is 0.8-2.0 m); qpos[1]
# (rootz) is relative to its 1.25 m start
_SHOWN: dict[str, dict] = {
    "walker2d": {"camera": (("track_body", 1), ("distance", 4.0), ("elevation", -18.0),
                            ("azimuth", 90.0)),
                 "quantities": (("torso_x", "qpos", 0), ("torso_height", "body_z", 1),
                                ("torso_angle", "qpos", 2), ("forward_velocity", "qvel", 0)),
                 "panels": ("torso_height", "forward_velocity")},
    "inverted_pendulum": {"camera": (("lookat", (0.0, 0.0, 0.2)), ("distance", 2.4),
                                     ("elevation", -10.0), ("azimuth", 90.0)),
                          "quantities": (("cart_position", "qpos", 0), ("pole_angle", "qpos", 1)),
                          "panels": ("pole_angle", "cart_position")},
}


def render_spec(name: str) -> RenderSpec:
    """What evaluation shows of brax's port `name`: frames of its `sys.mj_model` (the port is built
    when drawn) at the recorded qpos, its camera (the model's framing where none is set)."""
    def model() -> tuple:
        env = BraxMJXEnv(name).brax_env
        return env.sys.mj_model, float(env.dt)

    return RenderSpec("mujoco", model, **_SHOWN.get(name, {}))


class BraxMJXEnv(Env):
    """One brax `PipelineEnv` on MJX, exposing termination (brax `done`) as `terminated`."""

    def __init__(self, name: str, **kwargs):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*not actively being maintained.*")
            from brax import envs as brax_envs  # start-up: brax, brax ports only

            self.brax_env = brax_envs.get_environment(name, backend="mjx", **kwargs)
        self.name = name

    def reset(self, rng: jax.Array) -> EnvState:
        s = self.brax_env.reset(rng)
        return initial_state(s, s.obs)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        s = self.brax_env.step(state.inner, action)
        return state.replace(inner=s, obs=s.obs, final_obs=s.obs,
                             reward=jnp.asarray(s.reward, jnp.float32),
                             terminated=jnp.asarray(s.done).astype(bool),  # brax: done is 0.0 / 1.0
                             truncated=jnp.zeros((), bool))

    def physics(self, state: EnvState) -> dict[str, jax.Array]:
        """qpos, qvel and the bodies' world heights body_z [nbody] of the mjx.Data."""
        ps = state.inner.pipeline_state
        return {"qpos": ps.qpos, "qvel": ps.qvel, "body_z": ps.xpos[..., 2]}

    @property
    def render_spec(self) -> RenderSpec:
        return render_spec(self.name)

    @property
    def observation_size(self) -> int:
        if self.name in BRAX_ENVS:  # brax's own property runs an (eager) MJX reset
            return BRAX_ENVS[self.name][0]
        return int(self.brax_env.observation_size)

    @property
    def action_size(self) -> int:
        return int(self.brax_env.action_size)
