"""brax's MuJoCo ports on the MJX backend (`backend="mjx"` passed explicitly: brax defaults to
`generalized`), adapted to `EnvState`.

brax's `inverted_pendulum` (obs 4, act 1) and `walker2d` (obs 17, act 6) behave like gymnasium's
*v4* envs (reward on the terminal step, Euler integrator, v4 foot friction), not v5. Actions are in
[-1, 1]; brax rescales them to the actuators' control range. brax reports termination through
`done`; time limits are added by our `TimeLimit` wrapper, so a brax step is never a truncation.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp

from oc_jax.envs.base import Env, EnvState, initial_state

BRAX_ENVS = ("inverted_pendulum", "walker2d")


class BraxMJXEnv(Env):
    """One brax `PipelineEnv` on MJX, exposing termination (brax `done`) as `terminated`."""

    def __init__(self, name: str, **kwargs):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*not actively being maintained.*")
            from brax import envs as brax_envs

            self.brax_env = brax_envs.get_environment(name, backend="mjx", **kwargs)
        self.name = name

    def reset(self, rng: jax.Array) -> EnvState:
        s = self.brax_env.reset(rng)
        return initial_state(s, s.obs)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        s = self.brax_env.step(state.inner, action)
        return state.replace(inner=s, obs=s.obs, final_obs=s.obs,
                             reward=jnp.asarray(s.reward, jnp.float32),
                             terminated=jax.lax.convert_element_type(s.done > 0.5, bool),
                             truncated=jnp.zeros((), bool))

    @property
    def observation_size(self) -> int:
        return int(self.brax_env.observation_size)

    @property
    def action_size(self) -> int:
        return int(self.brax_env.action_size)
