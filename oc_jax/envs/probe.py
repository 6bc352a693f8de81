"""Tiny pure-JAX probe environments with known answers, for tests (rejax-style).

* `ConstantRewardEnv`: reward 1 every step, never terminates; with correct time-limit bootstrapping
  Q_Omega(s, w) = 1 / (1 - gamma) for every option (treating truncation as terminal gives less).
* `CounterEnv`: obs = [t, u] with u drawn fresh at every reset; terminates when t reaches
  `terminate_at` (0 = never), reward = t. Used to check termination/truncation flags and resets.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from oc_jax.envs.base import Env, EnvState, initial_state


class ConstantRewardEnv(Env):
    def __init__(self, obs_size: int = 2, action_size: int = 1):
        self._obs_size, self._action_size = obs_size, action_size

    def reset(self, rng: jax.Array) -> EnvState:
        obs = jax.random.uniform(rng, (self._obs_size,), minval=-1.0, maxval=1.0)
        return initial_state(obs, obs)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return state.replace(reward=jnp.ones((), jnp.float32), terminated=jnp.zeros((), bool),
                             truncated=jnp.zeros((), bool))

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._action_size


class CounterEnv(Env):
    def __init__(self, terminate_at: int = 0):
        self.terminate_at = terminate_at

    def reset(self, rng: jax.Array) -> EnvState:
        obs = jnp.stack([jnp.zeros(()), jax.random.uniform(rng)])
        return initial_state(obs, obs)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        t = state.obs[0] + 1.0
        obs = state.obs.at[0].set(t)
        terminated = (t >= self.terminate_at) if self.terminate_at > 0 else jnp.zeros((), bool)
        return state.replace(inner=obs, obs=obs, final_obs=obs, reward=t.astype(jnp.float32),
                             terminated=jnp.asarray(terminated), truncated=jnp.zeros((), bool))

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 1
