"""A k-ply search opponent for any env, through its pure ``step``.

``kply(env, depth)`` returns a policy ``policy(state, key) -> action`` (one unbatched state;
vmap for batches) that looks ``depth`` moves ahead by negamax over ``env.step`` and plays a best
move, ties broken uniformly at random with ``key``. It needs nothing but the env contract, so it
works for offzero's TicTacToe and for every pgx game alike (``env=pgx:<id> opponent=ply2``).

Values are from the point of view of the player to move: a move's value is its reward (to the
mover) plus, when the game goes on, ``DISCOUNT`` times the next state's value, negated when the
other player moves next (two-player zero-sum) and kept when the same player moves again (or in
one-player envs). Finished states and the search horizon are worth 0; illegal moves are never
chosen. The discount below 1 makes a win now better than the same win later and a loss later
better than a loss now. So with ``depth >= 1`` it wins when it can, and with ``depth >= 2`` it
blocks when it must (every move that lets the opponent win at once is worth less than one that
does not); with nothing to win or block it plays a random legal move (muzero-general's TicTacToe
and Connect4 experts do the same, with a fixed scan order for their ties).

Cost: ``num_actions ** depth`` env steps per decision, all in one vmapped program (49 for
Connect Four at depth 2; chess's 4672 actions make depth 2 impractical).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from offzero.envs.core import State
from offzero.envs.opponents import random_legal

DISCOUNT = 0.99
MAX_DEPTH = 4


def _q_values(env: Any, state: State, depth: int) -> jax.Array:
    """``[A]`` the ``depth``-ply value of each action at ``state`` (``-inf`` where illegal)."""
    def q(action: jax.Array) -> jax.Array:
        nxt = env.step(state, action)
        if depth == 1:
            return nxt.reward
        later = _value(env, nxt, depth - 1)
        later = jnp.where(nxt.current_player == state.current_player, later, -later)
        return nxt.reward + jnp.where(nxt.done, 0.0, DISCOUNT * later)

    values = jax.vmap(q)(jnp.arange(env.num_actions, dtype=jnp.int32))
    return jnp.where(state.legal_action_mask, values, -jnp.inf)


def _value(env: Any, state: State, depth: int) -> jax.Array:
    """The ``depth``-ply value of ``state`` to its player to move (0 when finished)."""
    return jnp.where(state.done, 0.0, jnp.max(_q_values(env, state, depth)))


def kply(env: Any, depth: int = 2) -> Callable[[State, jax.Array], jax.Array]:
    """The ``depth``-ply search policy of ``env`` (``1 <= depth <= MAX_DEPTH``)."""
    if isinstance(depth, bool) or not isinstance(depth, int) or not 1 <= depth <= MAX_DEPTH:
        raise ValueError(f"kply: depth must be an integer in [1, {MAX_DEPTH}], got {depth!r}")

    def policy(state: State, key: jax.Array) -> jax.Array:
        q = _q_values(env, state, depth)
        best = state.legal_action_mask & (q >= jnp.max(q) - 1e-6)
        return random_legal(key, best)

    return policy
