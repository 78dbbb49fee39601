"""TicTacToe opponents: pure JAX policies ``policy(state, key) -> action`` (int32 scalar).

(``random`` works for any env; the k-ply search opponent of any env is ``offzero.envs.kply``,
``get_opponent("ply2", env)``.)

Each takes one (unbatched) ``TicTacToe`` state and plays for ``state.current_player``; vmap for
batches. All are jit/vmap-able and deterministic given the key.

* ``expert``: muzero-general's ``expert_action`` exactly. A uniformly random legal
  cell is drawn first; then lines are scanned in the order row 0, col 0, row 1, col 1, row 2,
  col 2, main diagonal, anti-diagonal. A line with |sum| == 2 sets the action to its (only) empty
  cell and, if the two marks are the expert's own, wins at once. Net priority: the first win in
  scan order, else a block of the *last* threat in scan order, else the random cell.
* ``random``: a uniformly random legal cell.
* ``minimax``: perfect play from a table of optimal moves over all 3^9 board encodings, built
  once in numpy by memoised negamax (``minimax_table``). Scores prefer quicker wins and slower
  losses (a win with e empty cells left scores 1 + e). Ties between optimal moves are broken
  **uniformly at random with the key** (not "first"), so games against it vary.

On a finished or full board (no legal cell) every policy returns 0; the env ignores actions on
finished states.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from offzero.envs.core import State
from offzero.envs.tictactoe import LINES, line_sums, mark_of

Policy = Callable[[State, jax.Array], jax.Array]


def random_legal(key: jax.Array, mask: jax.Array) -> jax.Array:
    """A uniformly random index among the True entries of ``mask`` ``[A]`` (0 if none).

    Uses one uniform draw and a cumulative count rather than a Gumbel per action.
    """
    count = jnp.sum(mask, dtype=jnp.int32)
    k = jnp.floor(jax.random.uniform(key) * count).astype(jnp.int32)
    k = jnp.minimum(k, count - 1)
    return jnp.argmax(jnp.cumsum(mask, dtype=jnp.int32) > k).astype(jnp.int32)


def random(state: State, key: jax.Array) -> jax.Array:
    """A uniformly random legal move for ``state`` (int32 scalar)."""
    return random_legal(key, state.legal_action_mask)


def _first(flags: jax.Array) -> jax.Array:
    """One-hot of the first True of ``flags`` ``[L]`` (all False if none)."""
    return flags & (jnp.cumsum(flags) == 1)


def _last(flags: jax.Array) -> jax.Array:
    """One-hot of the last True of ``flags`` ``[L]`` (all False if none)."""
    return flags & (jnp.cumsum(flags[::-1])[::-1] == 1)


def expert(state: State, key: jax.Array) -> jax.Array:
    """muzero-general's TicTacToe expert for the player to move (int32 scalar)."""
    board = state.inner
    mark = mark_of(state.current_player)
    action = random_legal(key, state.legal_action_mask)
    sums = line_sums(board).astype(jnp.int32)
    # When |sum| == 2 the line has exactly one empty cell, so the index-weighted count of its
    # empty cells is that cell.
    empty = (board == 0).astype(jnp.int32)
    gap = jnp.stack([a * empty[a] + b * empty[b] + c * empty[c] for a, b, c in LINES])
    win = sums == 2 * mark
    threat = sums == -2 * mark
    win_cell = jnp.sum(jnp.where(_first(win), gap, 0))
    block_cell = jnp.sum(jnp.where(_last(threat), gap, 0))
    action = jnp.where(jnp.any(threat), block_cell, action)
    return jnp.where(jnp.any(win), win_cell, action).astype(jnp.int32)


_WINNING = [tuple(line) for line in LINES.tolist()]


def _has_line(board: tuple[int, ...], mark: int) -> bool:
    return any(board[a] == board[b] == board[c] == mark for a, b, c in _WINNING)


def _children(board: tuple[int, ...], mark: int):
    for c in range(9):
        if board[c] == 0:
            yield board[:c] + (mark,) + board[c + 1:]


@functools.cache
def _score(board: tuple[int, ...], mark: int) -> int:
    """Value of ``board`` to ``mark``, who is to move (the opponent moved last)."""
    empties = board.count(0)
    if _has_line(board, -mark):
        return -(1 + empties)
    if empties == 0:
        return 0
    return max(-_score(child, -mark) for child in _children(board, mark))


def _decode(code: int) -> tuple[int, ...]:
    """The board of a ``board_code``."""
    digits = [(code // 3**c) % 3 for c in range(9)]
    return tuple(0 if d == 0 else (1 if d == 1 else -1) for d in digits)


def _negamax_table() -> np.ndarray:
    table = np.zeros((3**9, 9), dtype=bool)
    for code in range(3**9):
        board = _decode(code)
        legal = np.array([v == 0 for v in board])
        balance = sum(board)
        mark = 1 if balance == 0 else -1
        if balance not in (0, 1) or _has_line(board, 1) or _has_line(board, -1) or not legal.any():
            table[code] = legal  # unreachable or finished: any legal cell
            continue
        scores = np.full(9, -100)
        for c in np.flatnonzero(legal):
            child = board[:c] + (mark,) + board[c + 1:]
            scores[c] = -_score(child, -mark)
        table[code] = scores == scores.max()
    return table


@functools.cache
def minimax_table() -> np.ndarray:
    """Optimal moves ``[3**9, 9]`` bool, indexed by ``board_code`` (built once, cached)."""
    return _negamax_table()


@functools.cache
def minimax_values() -> np.ndarray:
    """Perfect-play value ``[3**9]`` int8 of each board to the player to move (X when the marks
    are even, else O): +1 a win, 0 a draw, -1 a loss; 0 for boards no game reaches."""
    values = np.zeros(3**9, np.int8)
    for code in range(3**9):
        board = _decode(code)
        if sum(board) in (0, 1):
            values[code] = np.sign(_score(board, 1 if sum(board) == 0 else -1))
    return values


def board_code(board: jax.Array) -> jax.Array:
    """Base-3 code of boards ``[..., 9]`` of {-1, 0, +1}: digit 0 empty, 1 for +1, 2 for -1."""
    digits = jnp.where(board == 1, 1, jnp.where(board == -1, 2, 0)).astype(jnp.int32)
    return digits @ jnp.asarray(3 ** np.arange(9), jnp.int32)


def minimax(state: State, key: jax.Array) -> jax.Array:
    """A perfect-play move for the player to move, ties broken uniformly with ``key``."""
    optimal = jnp.asarray(minimax_table())[board_code(state.inner)]
    return random_legal(key, optimal & state.legal_action_mask)


OPPONENTS: dict[str, Policy] = {"expert": expert, "random": random, "minimax": minimax}


def get_opponent(name: str, env=None) -> Policy:
    """The opponent policy called ``name``: one of ``OPPONENTS`` (TicTacToe states only), or
    ``"ply<k>"``, the k-ply search of ``env`` (``offzero.envs.kply``; any env). ValueError
    otherwise."""
    if isinstance(name, str) and name.startswith("ply") and name[3:].isdigit() and env is not None:
        from offzero.envs.kply import kply

        return kply(env, int(name[3:]))
    try:
        return OPPONENTS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown opponent {name!r}; expected one of {sorted(OPPONENTS)} or ply1..ply4 "
            "(with an env)"
        ) from None
