"""TicTacToe as a pure JAX two-player environment (muzero-general's ``games/tictactoe.py``).

Board cells hold +1 (player 0, who moves first), -1 (player 1) or 0 (empty); actions 0..8 are
cells in row-major order, ``(action // 3, action % 3)``. The mover who completes a row, column or
diagonal gets reward 20 and the game terminates; a full board without a line is a draw (reward 0,
terminated). ``current_player`` alternates 0, 1, 0, ... and the legal-action mask is the set of
empty cells. The observation is ``[3, 3, 3]`` float32, laid out ``[plane, row, col]``: plane 0 =
cells with +1, plane 1 = cells with -1, plane 2 = the constant mark (+1 or -1) of the player to
move.

Illegal moves (design choice). The original (muzero-general) silently overwrites an occupied
cell. Here an occupied cell is illegal and follows the shared contract of ``core.finish_step``:
the board is left unchanged, the episode terminates with reward 0 and ``illegal_action = True``,
so callers can always detect it. For greedy paths below the MCTS root that contain illegal moves
(docs/decisions.md, "Illegal moves end the episode"), this makes the clone absorbing from the
illegal move on.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from offzero.envs.core import State, check_action, check_state, finish_step

WIN_REWARD = 20.0

# The 8 lines in the scan order of muzero-general's expert_action: row 0, col 0, row 1, col 1,
# row 2, col 2, main diagonal, anti-diagonal. Cells are flat row-major indices.
LINES = np.array(
    [[0, 1, 2], [0, 3, 6], [3, 4, 5], [1, 4, 7], [6, 7, 8], [2, 5, 8], [0, 4, 8], [2, 4, 6]],
    dtype=np.int32,
)


def line_sums(board: jax.Array) -> jax.Array:
    """Sums of the 8 lines in scan order. board ``[9]`` -> ``[8]`` (same dtype).

    Static element indexing only (no gather), so it fuses into one elementwise loop under vmap.
    """
    return jnp.stack([board[a] + board[b] + board[c] for a, b, c in LINES])


def mark_of(player: jax.Array) -> jax.Array:
    """The board mark of ``player``: +1 for player 0, -1 for player 1 (int8 scalar)."""
    return (1 - 2 * player).astype(jnp.int8)


class TicTacToe:
    """Two-player TicTacToe. ``State.inner`` is the board ``[9]`` int8 (row-major)."""

    name = "tictactoe"
    num_actions = 9
    observation_shape = (3, 3, 3)
    num_players = 2
    max_episode_steps = 9
    stochastic_reset = False

    def _observe(self, board: jax.Array, player: jax.Array) -> jax.Array:
        grid = board.reshape(3, 3)
        to_move = jnp.full((3, 3), mark_of(player), jnp.float32)
        return jnp.stack([grid == 1, grid == -1, to_move]).astype(jnp.float32)

    def state_from(self, board: jax.Array, current_player: int | jax.Array | None = None) -> State:
        """A state for a given board ``[3, 3]`` or ``[9]`` of {-1, 0, +1} (for tests and tools).

        ``current_player`` defaults to the one implied by the counts (player 0 iff equal counts).
        ``terminated`` is set if the board has a line or is full; ``step_count`` = marks placed.
        """
        board = jnp.asarray(board, jnp.int8).reshape(9)
        placed = jnp.sum(board != 0).astype(jnp.int32)
        if current_player is None:
            current_player = (jnp.sum(board) != 0).astype(jnp.int32)
        current_player = jnp.asarray(current_player, jnp.int32)
        sums = line_sums(board)
        ended = jnp.any(jnp.abs(sums) == 3) | (placed == 9)
        return State(
            observation=self._observe(board, current_player),
            reward=jnp.zeros((), jnp.float32),
            terminated=ended,
            truncated=jnp.zeros((), jnp.bool_),
            legal_action_mask=board == 0,
            current_player=current_player,
            step_count=placed,
            illegal_action=jnp.zeros((), jnp.bool_),
            inner=board,
        )

    def reset(self, key: jax.Array) -> State:
        """The empty board, player 0 (+1) to move; ``key`` is unused."""
        del key
        return self.state_from(jnp.zeros((9,), jnp.int8), 0)

    def step(self, state: State, action: jax.Array) -> State:
        """The player to move puts its mark on cell ``action`` (int32 scalar in [0, 9))."""
        action = check_action(self, action)
        check_state(self, state)
        mark = mark_of(state.current_player)
        board = jnp.where(jnp.arange(9) == action, mark, state.inner)
        won = jnp.any(line_sums(board) == 3 * mark)
        full = jnp.all(board != 0)
        player = 1 - state.current_player
        new = state.replace(
            observation=self._observe(board, player),
            inner=board,
            reward=jnp.where(won, WIN_REWARD, 0.0).astype(jnp.float32),
            terminated=won | full,
            legal_action_mask=board == 0,
            current_player=player,
        )
        return finish_step(self, state, action, new)
