"""Running observation normalisation and reward scaling (Stable-Baselines3 `VecNormalize` semantics).

The statistics are brax's Welford running mean/variance (`brax.training.acme.running_statistics`); this
module only decides *when* they are updated and how they are applied, identically for every env driver:

* observations: on arrival of each env step the statistics are updated with the observations the envs
  continue from (the first observations of new episodes included, the final observation of a finished
  episode not), then every observation the agent sees at that step -- s_{t+1} before auto-reset for
  the bootstrap, and the observation it acts on next -- is normalised with the *same* statistics and
  clipped to +-`OBS_CLIP`. So s_{t+1} has one normalised value, stored both as `next_obs` of step t
  and `obs` of step t+1, and the PPO ratio starts at exactly 1 in the update.
* rewards: a per-env discounted return R <- gamma R + r is tracked (reset at episode ends); rewards are
  divided by the running std of R and clipped to +-`REWARD_CLIP` (no mean subtraction).

Both are switched by traced bool hyper-parameters (`hp.normalize_obs`, `hp.normalize_reward`), so the
statistics are always kept (cheap) and a switched-off run sees raw values exactly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from flax import struct

from oc_jax.core.config import HParams

OBS_CLIP = 10.0  # SB3 VecNormalize clip_obs
REWARD_CLIP = 10.0  # SB3 VecNormalize clip_reward
RETURN_EPS = 1e-8


@struct.dataclass
class NormState:
    """Normaliser state of one seed's envs."""

    obs: running_statistics.RunningStatisticsState  # over observation vectors [D]
    ret: running_statistics.RunningStatisticsState  # over discounted returns (scalar)
    discounted_return: jax.Array  # [N] running discounted return per env


def init_norm(obs_size: int, num_envs: int) -> NormState:
    return NormState(
        obs=running_statistics.init_state(jax.ShapeDtypeStruct((obs_size,), jnp.float32)),
        ret=running_statistics.init_state(jax.ShapeDtypeStruct((), jnp.float32)),
        discounted_return=jnp.zeros((num_envs,), jnp.float32))


def update_obs(norm: NormState, raw_obs: jax.Array) -> NormState:
    """Add a batch of raw observations [N, D] to the running statistics."""
    return norm.replace(obs=running_statistics.update(norm.obs, raw_obs))


def normalize_obs(norm: NormState, raw_obs: jax.Array, hp: HParams) -> jax.Array:
    """The agent's view of raw observations [..., D]: normalised and clipped when switched on."""
    z = running_statistics.normalize(raw_obs, norm.obs, max_abs_value=OBS_CLIP)
    return jnp.where(hp.normalize_obs, z, raw_obs)


def scale_reward(norm: NormState, reward: jax.Array, done: jax.Array,
                 hp: HParams) -> tuple[NormState, jax.Array]:
    """reward [N] -> (state, the learner's reward [N]); the return tracker restarts where done."""
    ret = norm.discounted_return * hp.gamma + reward
    stats = running_statistics.update(norm.ret, ret)
    scaled = jnp.clip(reward / jnp.sqrt(jnp.square(stats.std) + RETURN_EPS), -REWARD_CLIP, REWARD_CLIP)
    norm = norm.replace(ret=stats, discounted_return=jnp.where(done, 0.0, ret))
    return norm, jnp.where(hp.normalize_reward, scaled, reward)
