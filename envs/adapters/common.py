"""Helpers the library adapters share: fixed dtypes for the wrapped state, and a start state."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from offzero.envs.core import State


def strong(tree: Any) -> Any:
    """Every leaf as a strongly typed array of its own dtype.

    Libraries build start states from Python scalars (``jnp.asarray(0)`` is *weakly* typed), while
    their steps return strongly typed arrays; a state whose types change between reset and step
    retraces every jitted step and breaks ``lax.scan`` carries.
    """
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.result_type(x)), tree)


def like(new: Any, old: Any) -> Any:
    """``new`` with every leaf cast to the dtype of the same leaf of ``old`` (strongly typed)."""
    return jax.tree.map(lambda n, o: jnp.asarray(n, o.dtype), new, old)


def start_state(observation: jax.Array, legal: jax.Array, player: jax.Array, inner: Any) -> State:
    """A fresh (step 0, reward 0, unfinished) contract state around a library's start state."""
    false = jnp.zeros((), jnp.bool_)
    return State(
        observation=jnp.asarray(observation, jnp.float32),
        reward=jnp.zeros((), jnp.float32),
        terminated=false,
        truncated=false,
        legal_action_mask=jnp.asarray(legal, jnp.bool_),
        current_player=jnp.asarray(player, jnp.int32),
        step_count=jnp.zeros((), jnp.int32),
        illegal_action=false,
        inner=strong(inner),
    )
