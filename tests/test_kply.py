"""The k-ply search opponent: it wins when it can and blocks when it must, through nothing but
an env's pure step (offzero's TicTacToe, pgx's games)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero.envs import TicTacToe, get_opponent, kply, make
from offzero.envs.tictactoe import LINES


def _random_states(env, n, key, max_moves):
    """States reached by random legal play, up to ``max_moves`` moves in, some finished."""
    def play(key):
        k_len, k_play = jax.random.split(key)
        length = jax.random.randint(k_len, (), 0, max_moves + 1)

        state = env.reset(key)

        def step(t, carry):
            state, key = carry
            key, k = jax.random.split(key)
            logits = jnp.where(state.legal_action_mask, 0.0, -jnp.inf)
            action = jax.random.categorical(k, logits).astype(jnp.int32)
            moved = env.step(state, action)
            keep = (t < length) & ~state.done
            return jax.tree.map(lambda a, b: jnp.where(keep, a, b), moved, state), key

        return jax.lax.fori_loop(0, max_moves, step, (state, k_play))[0]

    return jax.jit(jax.vmap(play))(jax.random.split(key, n))


def _wins_and_threats(board, mark):
    """Cells that complete a line for ``mark`` (wins) and for the other mark (threats)."""
    wins, threats = set(), set()
    for line in LINES:
        vals = [board[c] for c in line]
        empty = [c for c in line if board[c] == 0]
        if len(empty) == 1 and sum(vals) == 2 * mark:
            wins.add(empty[0])
        if len(empty) == 1 and sum(vals) == -2 * mark:
            threats.add(empty[0])
    return wins, threats


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_kply_wins_when_it_can_and_blocks_when_it_must_in_tictactoe(depth):
    env = TicTacToe()
    states = _random_states(env, 400, jax.random.PRNGKey(depth), 7)
    policy = jax.jit(jax.vmap(kply(env, depth)))
    actions = np.asarray(policy(states, jax.random.split(jax.random.PRNGKey(9), 400)))
    boards, players = np.asarray(states.inner), np.asarray(states.current_player)
    done, legal = np.asarray(states.done), np.asarray(states.legal_action_mask)
    checked = {"win": 0, "block": 0}
    for board, player, finished, mask, action in zip(boards, players, done, legal, actions,
                                                     strict=True):
        if finished:
            continue
        assert mask[action]
        wins, threats = _wins_and_threats(board.tolist(), 1 - 2 * int(player))
        if wins:
            assert action in wins
            checked["win"] += 1
        elif len(threats) == 1 and depth >= 2:  # (two threats: every move loses)
            assert action in threats
            checked["block"] += 1
    assert checked["win"] > 20 and (depth == 1 or checked["block"] > 20), checked


def test_kply_breaks_ties_at_random_and_checks_its_depth():
    env = TicTacToe()
    start = env.reset(jax.random.PRNGKey(0))
    policy = jax.jit(kply(env, 1))
    picks = {int(policy(start, jax.random.PRNGKey(k))) for k in range(40)}
    assert len(picks) > 4  # nothing to win on an empty board: a random legal cell
    for depth in (0, 5, 1.5, True):
        with pytest.raises(ValueError, match="depth"):
            kply(env, depth)
    assert get_opponent("random") is not None
    with pytest.raises(ValueError, match="ply1..ply4"):
        get_opponent("ply2")  # the search needs the env


def test_kply_plays_every_pgx_game_through_its_step():
    pytest.importorskip("pgx", reason='the pgx extra is not installed (pip install -e ".[pgx]")')
    env = make("pgx:connect_four")
    policy = jax.jit(get_opponent("ply2", env))
    state = env.reset(jax.random.PRNGKey(0))
    for a in (0, 1, 0, 1, 0):  # the first mover threatens column 0
        state = env.step(state, jnp.int32(a))
    assert int(state.current_player) == 1
    assert {int(policy(state, jax.random.PRNGKey(k))) for k in range(8)} == {0}  # blocks
    state = env.step(state, jnp.int32(6))
    assert {int(policy(state, jax.random.PRNGKey(k))) for k in range(8)} == {0}  # wins
    othello = make("pgx:othello")  # 65 actions, passes included
    start = othello.reset(jax.random.PRNGKey(0))
    move = int(jax.jit(kply(othello, 1))(start, jax.random.PRNGKey(1)))
    assert bool(start.legal_action_mask[move])
