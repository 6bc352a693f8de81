"""Networks of the option agent (flax linen), with parameters as plain pytrees.

Three separate networks, each a small MLP (default 64x64 tanh, the SB3 defaults the paper compared
against), orthogonally initialised as in SB3/CleanRL:

* `OptionPolicies`   -- pi_w(a|s): one Gaussian MLP per option, stacked over the option axis with
  `nn.vmap` (every parameter leaf has a leading [option_width] axis); state-independent log-std.
* `Terminations`     -- beta_w(s): one sigmoid MLP per option, stacked the same way.
* `Critic`           -- Q_Omega(s, .): one MLP with one output per option (with one option and
  `algo: ppo` this is the state-value critic V(s)).
* `OptionSelector`   -- logits of a learned softmax policy over options pi_Omega(w|s) (PPOC;
  `option_policy: softmax`); absent for the paper's epsilon-greedy policy over options.
* `Interest`         -- interest functions I_w(s) in (0, 1) (Khetarpal et al. 2020, "Options of
  Interest"; config `interest`): one MLP with one sigmoid output per option; the policy over options
  becomes pi_I(w|s) ~ I_w(s) pi_Omega(w|s) (losses.py). Absent unless switched on.

`algo: ppo` has no terminations (beta = 0 everywhere, no parameters): PPO is the option agent with one
option that never terminates, so both share every loss and update function.

Stacking over options makes "update option w" a slice of the option axis, so the learner can give
each option its own optimizer state with `jax.vmap` (see learner.py).

Padded networks (`padded=True`, config `max_options`): the option axis is `max_options` wide and the
number of active options k is traced (`HParams.num_options`; `active` gives the [O] mask).
`init(rng, obs_size, num_options=k)` gives the active slots exactly the parameters the plain
k-option networks get from the same key (every k's init is computed and the right one selected,
so no key or orthogonal init depends on the width); inactive slots hold the full-width init.

Actions: the Gaussian sample is *clipped* to the env's bounds before it is sent to the env (SB3's
choice); the log-probability is that of the unclipped sample, which is what the PPO ratio needs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

ACTIVATION_FNS: dict[str, Callable] = {"tanh": nn.tanh, "relu": nn.relu, "elu": nn.elu,
                                       "gelu": nn.gelu}


def orthogonal(scale: float) -> Callable:
    """`nn.initializers.orthogonal(scale)`, the same numbers, with the QR behind it evaluated one
    matrix at a time when the init is batched (vmapped seeds, options stacked with `nn.vmap`).

    A batched QR runs jaxlib's LAPACK kernels through `ParallelBatchMap`, which waits on sub-tasks
    queued on XLA:CPU's intra-op pool from inside a task of that pool. With two such QRs running at
    once on a 2-thread pool (2 cores) both threads wait and the program never finishes (seen with
    gdb: every worker parked, the main thread in `block_until_ready`). Under vmap this initializer
    maps the batch with `lax.map` on the CPU (a scan of single-matrix QRs, which LAPACK computes
    exactly as it computes each matrix of a batch); GPUs keep the batched QR (no such pool there).
    """
    base = nn.initializers.orthogonal(scale)

    def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        @jax.custom_batching.custom_vmap
        def draw(k):
            return base(k, shape, dtype)

        @draw.def_vmap
        def _batched(axis_size, in_batched, k):
            if not in_batched[0]:
                return draw(k), False
            # CPU: a scan of single-matrix QRs; other backends keep the batched QR they ran before
            return jax.lax.platform_dependent(k, cpu=lambda k: jax.lax.map(draw, k),
                                              default=jax.vmap(lambda k: base(k, shape, dtype))), True

        return draw(key)

    return init


class MLP(nn.Module):
    hidden_sizes: Sequence[int]
    out_dim: int
    activation: str = "tanh"
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATION_FNS[self.activation]
        for h in self.hidden_sizes:
            x = act(nn.Dense(h, kernel_init=orthogonal(np.sqrt(2)))(x))
        return nn.Dense(self.out_dim, kernel_init=orthogonal(self.out_scale))(x)


def _stacked_mlp(option_width: int) -> type[nn.Module]:
    return nn.vmap(MLP, variable_axes={"params": 0}, split_rngs={"params": True}, in_axes=None,
                   out_axes=-2, axis_size=option_width)


class OptionPolicies(nn.Module):
    """obs [..., D] -> (mean [..., O, A], log_std [O, A])."""

    option_width: int
    action_size: int
    hidden_sizes: Sequence[int]
    activation: str = "tanh"
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = _stacked_mlp(self.option_width)(self.hidden_sizes, self.action_size, self.activation,
                                              0.01, name="mean")(obs)
        log_std = self.param("log_std", nn.initializers.constant(self.init_log_std),
                             (self.option_width, self.action_size))
        return mean, log_std


class Terminations(nn.Module):
    """obs [..., D] -> beta [..., O] in (0, 1)."""

    option_width: int
    hidden_sizes: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        logits = _stacked_mlp(self.option_width)(self.hidden_sizes, 1, self.activation, 0.01,
                                                name="logit")(obs)
        return nn.sigmoid(logits[..., 0])


class Critic(nn.Module):
    """obs [..., D] -> Q_Omega(s, .) [..., O]."""

    option_width: int
    hidden_sizes: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, self.option_width, self.activation, 1.0, name="q")(obs)


class OptionSelector(nn.Module):
    """obs [..., D] -> logits of pi_Omega(.|s) [..., O] (small output init: near-uniform start)."""

    option_width: int
    hidden_sizes: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, self.option_width, self.activation, 0.01, name="logits")(obs)


class Interest(nn.Module):
    """obs [..., D] -> logits z_w(s) [..., O] of the interest functions I_w(s) = sigmoid(z_w(s))
    (small output init: I ~ 0.5 everywhere, so pi_I starts equal to pi_Omega)."""

    option_width: int
    hidden_sizes: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, self.option_width, self.activation, 0.01, name="interest")(obs)


class OptionCriticNets(NamedTuple):
    """The modules; params are a dict {'policy', 'termination', 'critic'[, 'selector'][, 'interest']}.

    `termination` is None for `algo: ppo` (beta = 0, no 'termination' params); `selector` is None
    for the epsilon-greedy policy over options (no 'selector' params); `interest` is None unless
    interest functions are switched on (no 'interest' params).
    """

    policy: OptionPolicies
    termination: Terminations | None
    critic: Critic
    selector: OptionSelector | None = None
    padded: bool = False  # option axis max_options wide, the active count traced
    interest: Interest | None = None

    @property
    def option_width(self) -> int:
        """Width of the option axis (max_options when padded)."""
        return self.critic.option_width

    def active(self, hp) -> jax.Array | None:
        """[O] bool mask of the active options (hp.num_options), or None when not padded."""
        if not self.padded:
            return None
        return jnp.arange(self.option_width) < hp.num_options

    def with_width(self, option_width: int) -> OptionCriticNets:
        """The same networks, `option_width` wide and not padded."""
        p, t, c, s, i = (None if m is None else m.clone(option_width=option_width)
                         for m in (self.policy, self.termination, self.critic, self.selector,
                                   self.interest))
        return OptionCriticNets(p, t, c, s, interest=i)

    def init(self, rng: jax.Array, obs_size: int, num_options: jax.Array | None = None) -> dict:
        """Parameters; padded networks take the traced active count `num_options` (default: all)."""
        if self.padded and num_options is not None:
            return self._init_padded(rng, obs_size, num_options)
        k1, k2, k3 = jax.random.split(rng, 3)
        k4 = jax.random.fold_in(rng, 3)  # selector key apart: the other keys match earlier versions
        x = jnp.zeros((obs_size,), jnp.float32)
        params = {"policy": self.policy.init(k1, x), "critic": self.critic.init(k3, x)}
        if self.termination is not None:
            params["termination"] = self.termination.init(k2, x)
        if self.selector is not None:
            params["selector"] = self.selector.init(k4, x)
        if self.interest is not None:
            params["interest"] = self.interest.init(jax.random.fold_in(rng, 4), x)
        return params

    def _init_padded(self, rng: jax.Array, obs_size: int, num_options: jax.Array) -> dict:
        """The plain k-option init in the first k slots of the full-width init, k = num_options."""
        width = self.option_width
        full = self.with_width(width).init(rng, obs_size)
        candidates = []
        for k in range(1, width + 1):
            plain = self.with_width(k).init(rng, obs_size)
            candidates.append(jax.tree.map(_pad_option_axis, plain, full))
        idx = jnp.clip(jnp.asarray(num_options).astype(jnp.int32) - 1, 0, width - 1)
        return jax.tree.map(lambda *xs: jnp.stack(xs)[idx], *candidates)

    def pi(self, params: dict, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.policy.apply(params["policy"], obs)

    def pi_w(self, params: dict, obs: jax.Array, option: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The Gaussian of each sample's own option pi_{w}(.|s): obs [B, D], option [B] ->
        (mean [B, A], log_std [B, A]); what acting samples and the losses score."""
        mean, log_std = self.pi(params, obs)  # [B, O, A], [O, A]
        return jnp.take_along_axis(mean, option[:, None, None], axis=1)[:, 0], log_std[option]

    def beta(self, params: dict, obs: jax.Array) -> jax.Array:
        if self.termination is None:
            return jnp.zeros(obs.shape[:-1] + (self.option_width,), jnp.float32)
        return self.termination.apply(params["termination"], obs)

    def q(self, params: dict, obs: jax.Array) -> jax.Array:
        return self.critic.apply(params["critic"], obs)

    def option_logits(self, params: dict, obs: jax.Array) -> jax.Array:
        """Logits of the learned policy over options (only with a selector)."""
        return self.selector.apply(params["selector"], obs)

    def interest_logits(self, params: dict, obs: jax.Array) -> jax.Array:
        """z_w(s) [..., O], I_w(s) = sigmoid(z_w(s)) (only with interest functions)."""
        return self.interest.apply(params["interest"], obs)


def _pad_option_axis(plain: jax.Array, full: jax.Array) -> jax.Array:
    """`full` with `plain` in the first k entries of the one axis where their shapes differ (the
    option axis; `plain` itself when the shapes agree)."""
    diff = [a for a, (p, f) in enumerate(zip(plain.shape, full.shape)) if p != f]
    if not diff:
        return plain
    k = plain.shape[diff[0]]
    rest = jax.lax.slice_in_dim(full, k, full.shape[diff[0]], axis=diff[0])
    return jnp.concatenate([plain, rest], axis=diff[0])


def make_networks(option_width: int, action_size: int, hidden_sizes: Sequence[int] = (64, 64),
                  activation: str = "tanh", init_log_std: float = 0.0, terminations: bool = True,
                  option_policy: str = "epsilon_greedy", padded: bool = False,
                  interest: bool = False) -> OptionCriticNets:
    hs = tuple(hidden_sizes)
    return OptionCriticNets(
        policy=OptionPolicies(option_width, action_size, hs, activation, init_log_std),
        termination=Terminations(option_width, hs, activation) if terminations else None,
        critic=Critic(option_width, hs, activation),
        selector=OptionSelector(option_width, hs, activation) if option_policy == "softmax" else None,
        padded=padded,
        interest=Interest(option_width, hs, activation) if interest else None,
    )


def networks_for(config, action_size: int) -> OptionCriticNets:
    """The networks a `Config` asks for (algo, option_policy, interest, sizes; max_options wide and
    padded when max_options is set)."""
    return make_networks(config.option_width, action_size, config.hidden_sizes, config.activation,
                         config.init_log_std, terminations=config.algo != "ppo",
                         option_policy=config.option_policy, padded=config.max_options is not None,
                         interest=config.interest)


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Diagonal Gaussian log-density, summed over the last (action) axis."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian, summed over the last axis."""
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e), axis=-1)
