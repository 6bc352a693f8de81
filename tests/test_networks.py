"""oc_jax/core/networks.py: the orthogonal initializer under vmap equals flax's, one QR at a time."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import pytest

from oc_jax.core.networks import orthogonal


@pytest.mark.parametrize("shape", [(17, 64), (64, 64), (64, 3)])
def test_orthogonal_matches_flax_unbatched_and_under_nested_vmap(shape):
    keys = jax.random.split(jax.random.PRNGKey(3), 6).reshape(3, 2, 2)  # [seeds, options, key]
    ours = jax.jit(jax.vmap(jax.vmap(lambda k: orthogonal(1.4)(k, shape))))(keys)
    flax = jax.jit(jax.vmap(jax.vmap(lambda k: nn.initializers.orthogonal(1.4)(k, shape))))(keys)
    assert ours.shape == (3, 2) + shape
    assert jnp.array_equal(ours, flax)  # bit for bit
    k = keys[1, 0]
    assert jnp.array_equal(orthogonal(0.01)(k, shape), nn.initializers.orthogonal(0.01)(k, shape))


def test_batched_init_runs_single_matrix_qrs():
    """The point of the wrapper: no batched LAPACK QR (ParallelBatchMap) in a vmapped init."""
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    hlo = jax.jit(jax.vmap(lambda k: orthogonal(1.0)(k, (17, 64)))).lower(keys).compile().as_text()
    qr = [line for line in hlo.splitlines() if 'custom_call_target="lapack_sgeqrf_ffi"' in line]
    assert qr and all("f32[64,17]" in line.split("custom-call")[0] for line in qr)
