"""Categorical value/reward support of muzero-general (its ``scalar_to_support`` and
``support_to_scalar``).

Scalars are squashed by ``h(x) = sign(x)(sqrt(|x|+1) - 1) + eps*x`` (eps = 0.001) and written as a
two-hot distribution over the ``2S+1`` integer atoms ``-S..S`` of the squashed space.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

EPS = 0.001


def h(x: jax.Array) -> jax.Array:
    """The invertible value transform; the ``eps*x`` term is not multiplied by the sign."""
    return jnp.sign(x) * (jnp.sqrt(jnp.abs(x) + 1.0) - 1.0) + EPS * x


def h_inv(y: jax.Array) -> jax.Array:
    """Exact inverse of :func:`h`.

    muzero-general writes ``((sqrt(1 + 4eps(|y|+1+eps)) - 1) / (2eps))^2 - 1``; the numerator
    cancels badly in float32, so we use the equal form ``2c / (sqrt(1 + 4eps c) + 1)``, c = |y|+1+eps.
    """
    c = jnp.abs(y) + 1.0 + EPS
    root = 2.0 * c / (jnp.sqrt(1.0 + 4.0 * EPS * c) + 1.0)
    return jnp.sign(y) * (root - 1.0) * (root + 1.0)


def scalar_to_support(x: jax.Array, support_size: int) -> jax.Array:
    """``[...]`` scalars -> ``[..., 2S+1]`` two-hot probabilities over the squashed atoms."""
    y = jnp.clip(h(x), -support_size, support_size)
    lo = jnp.floor(y)
    frac = y - lo
    idx = lo.astype(jnp.int32) + support_size
    size = 2 * support_size + 1
    # An index of ``size`` (y == S exactly, frac == 0) one-hots to zeros, so nothing spills over.
    return (1.0 - frac)[..., None] * jax.nn.one_hot(idx, size) + frac[..., None] * jax.nn.one_hot(
        idx + 1, size
    )


def support_to_scalar(logits: jax.Array, support_size: int) -> jax.Array:
    """``[..., 2S+1]`` logits -> ``[...]`` scalars: expectation in squashed space, then ``h^-1``."""
    atoms = jnp.arange(-support_size, support_size + 1, dtype=logits.dtype)
    y = jax.nn.softmax(logits, axis=-1) @ atoms
    return h_inv(y)
