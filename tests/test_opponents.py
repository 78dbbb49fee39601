"""TicTacToe opponents on hand-built boards, and minimax never losing."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero.envs import TicTacToe, expert, get_opponent, minimax, random
from offzero.envs.opponents import board_code, minimax_table, minimax_values

ENV = TicTacToe()
KEYS = jax.random.split(jax.random.PRNGKey(0), 200)


def _board(rows: str) -> np.ndarray:
    """'XO. ...' notation, rows separated by spaces: X = +1 (player 0), O = -1 (player 1)."""
    return np.array([{"X": 1, "O": -1, ".": 0}[c] for c in rows.replace(" ", "")])


@functools.cache
def _batched(policy):
    return jax.jit(jax.vmap(policy, in_axes=(None, 0)))


def _actions(policy, rows: str) -> np.ndarray:
    """``policy``'s action on the board under 200 keys ``[200]`` (one compile per policy)."""
    return np.asarray(_batched(policy)(ENV.state_from(_board(rows)), KEYS))


@pytest.mark.parametrize(
    "rows, expected, why",
    [
        ("XX. OO. ...", 2, "X wins row 0"),
        ("XX. XOO ..O", 2, "two wins for X (row 0, col 0): the first in scan order"),
        ("OO. ... XX.", 8, "X wins row 2 rather than blocking row 0"),
        ("X.O X.O ...", 6, "X wins col 0 (scan index 1) rather than blocking col 2 (index 5)"),
    ],
)
def test_expert_takes_a_win(rows, expected, why):
    np.testing.assert_array_equal(_actions(expert, rows), expected, why)


def test_expert_takes_a_win_as_player_one():
    # O to move (X has one more mark): O wins row 1 at cell 3 rather than block row 0 at cell 1.
    rows = "X.X .OO ..X"
    assert int(ENV.state_from(_board(rows)).current_player) == 1
    np.testing.assert_array_equal(_actions(expert, rows), 3)


def test_expert_blocks_the_last_threat_in_scan_order():
    # O to move. X threatens row 0 (gap 2, scan index 0) and the main diagonal (gap 4, index 6).
    rows = "XX. O.. O.X"
    state = ENV.state_from(_board(rows))
    assert int(state.current_player) == 1
    np.testing.assert_array_equal(_actions(expert, rows), 4)
    # Three threats: row 0 (gap 2), col 1 (gap 7, index 3), diagonal (gap 8, index 6).
    np.testing.assert_array_equal(_actions(expert, "XX. OX. O.."), 8)


def test_expert_without_threats_plays_uniformly_among_legal_cells():
    rows = "X.. .O. ..."
    actions = _actions(expert, rows)
    legal = np.flatnonzero(_board(rows) == 0)
    assert set(actions.tolist()) == set(legal.tolist())
    counts = np.bincount(actions, minlength=9)[legal]
    assert counts.min() > 200 / len(legal) / 3  # roughly uniform, not always the same cell


def test_random_is_uniform_over_legal_cells():
    rows = "XO. .X. O.."
    actions = _actions(random, rows)
    legal = np.flatnonzero(_board(rows) == 0)
    assert set(actions.tolist()) == set(legal.tolist())


def test_minimax_table_known_answers():
    table = minimax_table()
    assert table.shape == (3**9, 9) and table.dtype == bool
    # Empty board: every opening draws under perfect play.
    assert table[0].all()
    # X to move with a win on row 0 and an O threat on row 1: only the win is optimal.
    code = int(board_code(jnp.asarray(_board("XX. OO. ..."), jnp.int8)))
    np.testing.assert_array_equal(np.flatnonzero(table[code]), [2])
    # O to move after X's corner opening: only the centre avoids a loss.
    code = int(board_code(jnp.asarray(_board("X.. ... ..."), jnp.int8)))
    np.testing.assert_array_equal(np.flatnonzero(table[code]), [4])
    np.testing.assert_array_equal(_actions(minimax, "X.. ... ..."), 4)


def test_minimax_breaks_ties_at_random_among_optimal_moves():
    actions = _actions(minimax, "... ... ...")
    assert len(set(actions.tolist())) == 9


@jax.jit
def _play_games(keys, minimax_player, use_expert):
    """Games of minimax (as ``minimax_player``) vs the expert or random: winners ``[n]``.

    Winner -1 is a draw. Both opponents are traced in one program (one compile for all tests).
    """

    def game(key):
        def body(state, key_t):
            k_min, k_other = jax.random.split(key_t)
            other = jnp.where(use_expert, expert(state, k_other), random(state, k_other))
            mine = state.current_player == minimax_player
            nxt = ENV.step(state, jnp.where(mine, minimax(state, k_min), other))
            winner = jnp.where(nxt.reward > 0, state.current_player, -1)
            return nxt, (winner, nxt.illegal_action)

        final, (winners, illegal) = jax.lax.scan(body, ENV.reset(key), jax.random.split(key, 9))
        return winners.max(), illegal.any(), final.done

    return jax.vmap(game)(keys)


@pytest.mark.parametrize("opponent", ["expert", "random"])
@pytest.mark.parametrize("minimax_player", [0, 1])
def test_minimax_never_loses(minimax_player, opponent):
    keys = jax.random.split(jax.random.PRNGKey(minimax_player), 1000)
    winners, illegal, done = jax.device_get(
        _play_games(keys, jnp.int32(minimax_player), jnp.bool_(opponent == "expert")))
    assert done.all() and not illegal.any()
    lost = int(np.sum(winners == 1 - minimax_player))
    assert lost == 0, f"minimax lost {lost} of 1000 games"
    if opponent == "random":
        assert (winners == minimax_player).mean() > 0.5  # it also wins, not only draws


def test_get_opponent():
    assert get_opponent("expert") is expert and get_opponent("minimax") is minimax
    with pytest.raises(ValueError, match="expert.*minimax.*random"):
        get_opponent("alphazero")


def test_minimax_values_known_answers():
    values = minimax_values()
    value = lambda text: int(values[int(board_code(jnp.asarray(_board(text), jnp.int8)))])
    assert value("... ... ...") == 0  # TicTacToe is a draw
    assert value("XX. OO. ...") == 1  # X to move wins at once
    assert value("XXO O.. ...") == 1  # X forks with the centre
    assert value("XXO O.. X..") == 1  # O to move wins: after X's 6 it forks with 5
    assert value("XX. OXO ...") == -1  # O to move cannot stop all of X's three lines
    codes = board_code(jnp.asarray([_board("XX. OO. ..."), _board("... ... ...")], jnp.int8))
    assert codes.shape == (2,) and int(codes[1]) == 0  # batched codes
