"""Probe: does evaluating each sample's policy only under its own option's network make the update cheaper?

Today `losses.option_critic_loss` evaluates every option's policy MLP on every sample
([B, D] x [O, D, H] per layer) and takes the sample's own option's mean. The variant gathers each
sample's own option's weights ([B, D, H] per layer, a batched mat-vec) and scatters the mean back
into an [B, O, A] array of zeros, so the loss itself is unchanged. Both updates (`learner.update`,
K epochs x M minibatches) are compiled from the same rollout batch; the script prints whether the
updated parameters, optimizer states and metrics are bit-identical, and the best-of-6 time of each
(alternated).

    python experiments/probe_own_option_policy.py        # default config (2 options)
    python experiments/probe_own_option_policy.py num_options=4 horizon=5000 num_minibatches=50 \
        total_steps=10000                                  # 4 options, paper-sized update
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from oc_jax.core import learner, losses
from oc_jax.core.config import load, parse_overrides
from oc_jax.core.networks import ACTIVATION_FNS
from oc_jax.core.rollout import rollout
from oc_jax.core.train import make_train
from oc_jax.quiet import configure_runtime

ALL_OPTIONS = losses.option_critic_loss


def own_mean(nets, params: dict, obs: jax.Array, option: jax.Array) -> jax.Array:
    """The policy mean of each sample's own option: obs [B, D], option [B] -> [B, A]."""
    p = params["policy"]["params"]["mean"]
    layers = sorted(p, key=lambda s: int(s.split("_")[1]))
    act = ACTIVATION_FNS[nets.policy.activation]
    x = obs
    for i, name in enumerate(layers):
        x = jnp.einsum("bi,bio->bo", x, p[name]["kernel"][option]) + p[name]["bias"][option]
        x = act(x) if i < len(layers) - 1 else x
    return x


def own_option_loss(params: dict, nets, mb, hp):
    """option_critic_loss with the policy evaluated only under each sample's own option."""
    m = own_mean(nets, params, mb.obs, mb.option)
    log_std = params["policy"]["params"]["log_std"]

    class OwnPolicy:
        def __getattr__(self, k):
            return getattr(nets, k)

        def pi(self, params, obs):
            b = obs.shape[0]
            mean = jnp.zeros((b, nets.num_options, m.shape[-1]), m.dtype)
            return mean.at[jnp.arange(b), mb.option].set(m), log_std

    return ALL_OPTIONS(params, OwnPolicy(), mb, hp)


def main(argv: list[str]) -> int:
    cfg = load(None, parse_overrides(["total_steps=8192"] + argv))
    tr = make_train(cfg)
    nets, hp = tr.nets, cfg.hparams()
    state = jax.jit(tr.init)(jax.random.PRNGKey(0), hp)
    _, batch, _ = jax.jit(lambda s, k: rollout(tr.env, nets, s.params, hp, s.actor, k, cfg.rollout_length))(
        state, jax.random.PRNGKey(1))
    args = (state.params, state.opt_state, batch, jax.random.PRNGKey(2))

    def upd(p, o, b, k):
        return learner.update(nets, p, o, b, hp, k, cfg.update_epochs, cfg.num_minibatches, cfg.advantage)

    compiled, out = {}, {}
    for name, loss in [("all options", ALL_OPTIONS), ("own option", own_option_loss)]:
        learner.option_critic_loss = loss  # sgd_step looks the loss up at trace time
        compiled[name] = jax.jit(upd).lower(*args).compile()
        out[name] = jax.device_get(compiled[name](*args))
    learner.option_critic_loss = ALL_OPTIONS
    a, b = (jax.tree.leaves(v) for v in out.values())
    print("bit-identical:", all(np.array_equal(x, y) for x, y in zip(a, b)))
    steps = cfg.update_epochs * cfg.num_minibatches
    best = dict.fromkeys(compiled, float("inf"))
    for _ in range(6):
        for name, c in compiled.items():
            t = time.perf_counter()
            jax.block_until_ready(c(*args))
            best[name] = min(best[name], time.perf_counter() - t)
    for name, t in best.items():
        print(f"{name}: update {1e3 * t:.1f} ms, {1e3 * t / steps:.3f} ms per minibatch step")
    return 0


if __name__ == "__main__":
    configure_runtime()  # the XLA:CPU flag, before jax initialises its backend
    sys.exit(main(sys.argv[1:]))
