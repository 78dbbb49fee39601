"""Known-answer tests of the env rules (MiniGrid, TicTacToe), ``make`` and bad inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero.envs import AutoReset, Cartpole, MiniGrid, TicTacToe, make

KEY = jax.random.PRNGKey(0)


def _play(env, actions, state=None):
    state = env.reset(KEY) if state is None else state
    for a in actions:
        state = env.step(state, jnp.int32(a))
    return state


# ----------------------------------------------------------------------------- make


def test_make_builds_each_env_with_its_static_attributes():
    cp, grid, ttt = make("cartpole"), make("minigrid", n=4), make("tictactoe")
    assert isinstance(cp, Cartpole) and isinstance(grid, MiniGrid) and isinstance(ttt, TicTacToe)
    assert (cp.num_actions, cp.observation_shape, cp.num_players, cp.max_episode_steps) == (
        2, (4,), 1, 500)
    assert (grid.num_actions, grid.observation_shape, grid.max_episode_steps) == (2, (16,), 8)
    assert (ttt.num_actions, ttt.observation_shape, ttt.num_players, ttt.max_episode_steps) == (
        9, (3, 3, 3), 2, 9)
    assert make("minigrid").n == 3


@pytest.mark.parametrize(
    "name, kwargs, match",
    [
        ("pong", {}, "cartpole.*minigrid.*tictactoe"),
        ("minigrid", {"n": 1}, "n must be an integer >= 2"),
        ("minigrid", {"n": 2.5}, "n must be an integer >= 2"),
        ("minigrid", {"n": True}, "n must be an integer >= 2"),
        ("cartpole", {"n": 3}, "unknown kwargs"),
    ],
)
def test_make_rejects_bad_names_and_kwargs(name, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(name, **kwargs)


# ----------------------------------------------------------------------------- bad actions


@pytest.mark.parametrize("name", ["cartpole", "minigrid", "tictactoe"])
def test_bad_actions_raise_clear_errors(name):
    env = make(name)
    state = env.reset(KEY)
    with pytest.raises(ValueError, match="out of range"):
        env.step(state, env.num_actions)
    with pytest.raises(ValueError, match="out of range"):
        env.step(state, -1)
    with pytest.raises(TypeError, match="integer"):
        env.step(state, 1.0)
    with pytest.raises(TypeError, match="integer"):
        jax.jit(env.step)(state, jnp.float32(1.0))  # at trace time
    with pytest.raises(ValueError, match="scalar"):
        jax.jit(env.step)(state, jnp.zeros((2,), jnp.int32))
    batch = jax.vmap(env.reset)(jax.random.split(KEY, 3))
    with pytest.raises(ValueError, match="vmap"):
        env.step(batch, jnp.int32(0))  # a batch of states needs vmap


def test_traced_out_of_range_action_is_a_detectable_terminal_noop():
    env = make("minigrid", n=3)
    state = env.reset(KEY)
    out = jax.jit(env.step)(state, jnp.int32(7))
    assert bool(out.illegal_action) and bool(out.terminated) and float(out.reward) == 0.0
    np.testing.assert_array_equal(out.inner, state.inner)
    np.testing.assert_array_equal(out.step_count, state.step_count)


# ----------------------------------------------------------------------------- MiniGrid


def test_minigrid_shortest_path_reaches_goal_with_reward_10():
    env = MiniGrid(3)
    state = env.reset(KEY)
    np.testing.assert_array_equal(state.observation, np.eye(9, dtype=np.float32)[0])
    rewards = []
    for a in [0, 1, 0, 1]:  # down, right, down, right -> (2, 2)
        assert not bool(state.done)
        state = env.step(state, jnp.int32(a))
        rewards.append(float(state.reward))
    assert rewards == [0.0, 0.0, 0.0, 10.0]
    assert bool(state.terminated) and not bool(state.truncated)
    np.testing.assert_array_equal(state.inner, [2, 2])
    np.testing.assert_array_equal(state.observation, np.eye(9, dtype=np.float32)[8])


def test_minigrid_moves_row_major_and_wall_is_noop():
    env = MiniGrid(4)
    state = _play(env, [0])  # Down: row + 1 -> cell 4
    assert int(np.argmax(state.observation)) == 4
    state = _play(env, [1])  # Right: col + 1 -> cell 1
    assert int(np.argmax(state.observation)) == 1
    state = _play(env, [0, 0, 0, 0])  # the 4th Down hits the wall
    np.testing.assert_array_equal(state.inner, [3, 0])
    assert int(state.step_count) == 4 and not bool(state.done)
    np.testing.assert_array_equal(state.legal_action_mask, [True, True])


@pytest.mark.parametrize("n", [2, 3, 6])
def test_minigrid_truncates_after_2n_moves(n):
    env = MiniGrid(n)
    state = _play(env, [0] * (2 * n - 1))  # stuck at the bottom wall
    assert not bool(state.done)
    state = env.step(state, jnp.int32(0))
    assert bool(state.truncated) and not bool(state.terminated)
    assert int(state.step_count) == 2 * n and float(state.reward) == 0.0


def test_minigrid_goal_on_the_last_step_terminates_not_truncates():
    env = MiniGrid(2)
    state = _play(env, [0, 0, 0, 1])  # two wasted moves, goal on move 4 = 2n
    assert bool(state.terminated) and not bool(state.truncated) and float(state.reward) == 10.0


# ----------------------------------------------------------------------------- TicTacToe


def test_tictactoe_observation_planes_and_players():
    env = TicTacToe()
    state = env.reset(KEY)
    np.testing.assert_array_equal(state.observation[2], np.ones((3, 3)))
    state = _play(env, [4, 0])  # X centre, O top-left
    assert int(state.current_player) == 0
    np.testing.assert_array_equal(state.observation[0], [[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    np.testing.assert_array_equal(state.observation[1], [[1, 0, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(state.observation[2], np.ones((3, 3)))  # +1 to move
    state = env.step(state, jnp.int32(8))
    np.testing.assert_array_equal(state.observation[2], -np.ones((3, 3)))
    assert int(state.current_player) == 1
    expected = np.ones(9, bool)
    expected[[0, 4, 8]] = False
    np.testing.assert_array_equal(state.legal_action_mask, expected)


@pytest.mark.parametrize(
    "moves, winner_cells",
    [
        ([0, 3, 1, 4, 2], "row 0 by player 0"),
        ([0, 1, 3, 2, 6], "col 0 by player 0"),
        ([1, 0, 2, 4, 3, 8], "main diagonal by player 1"),
        ([0, 2, 1, 4, 3, 6], "anti-diagonal by player 1"),
    ],
)
def test_tictactoe_win_gives_20_to_the_mover_and_terminates(moves, winner_cells):
    env = TicTacToe()
    state = _play(env, moves[:-1])
    assert not bool(state.done) and float(state.reward) == 0.0
    mover = int(state.current_player)
    state = env.step(state, jnp.int32(moves[-1]))
    assert float(state.reward) == 20.0, winner_cells
    assert bool(state.terminated) and not bool(state.truncated)
    assert mover == (len(moves) - 1) % 2
    after = env.step(state, jnp.int32(int(np.flatnonzero(state.legal_action_mask)[0])))
    assert float(after.reward) == 0.0  # absorbing
    np.testing.assert_array_equal(after.inner, state.inner)


def test_tictactoe_full_board_is_a_draw():
    env = TicTacToe()
    state = _play(env, [0, 1, 2, 4, 3, 5, 7, 6, 8])
    # X O X / X O O / O X X: no line.
    np.testing.assert_array_equal(state.inner, [1, -1, 1, 1, -1, -1, -1, 1, 1])
    assert bool(state.terminated) and float(state.reward) == 0.0 and not bool(state.truncated)
    assert int(state.step_count) == 9 and not bool(state.legal_action_mask.any())


def test_tictactoe_occupied_cell_is_illegal_terminal_noop():
    env = TicTacToe()
    state = _play(env, [4, 0])
    for step in (env.step, jax.jit(env.step)):
        out = step(state, jnp.int32(4))
        np.testing.assert_array_equal(out.inner, state.inner)  # board unchanged
        np.testing.assert_array_equal(out.observation, state.observation)
        assert bool(out.illegal_action) and bool(out.terminated) and float(out.reward) == 0.0
        assert int(out.current_player) == int(state.current_player)
        again = step(out, jnp.int32(5))  # and absorbing afterwards
        np.testing.assert_array_equal(again.inner, state.inner)


def test_tictactoe_state_from_matches_play():
    env = TicTacToe()
    played = _play(env, [4, 0, 8])
    built = env.state_from(np.array([[-1, 0, 0], [0, 1, 0], [0, 0, 1]]))
    for field in ("observation", "legal_action_mask", "current_player", "step_count", "inner"):
        np.testing.assert_array_equal(getattr(built, field), getattr(played, field), field)


# ----------------------------------------------------------------------------- AutoReset


def test_auto_reset_starts_a_new_episode_after_done():
    env = AutoReset(MiniGrid(2))
    state = env.reset(KEY)
    for a in [0, 1]:
        state = env.step(state, jnp.int32(a), KEY)
    assert bool(state.terminated) and float(state.reward) == 10.0  # final state visible once
    state = env.step(state, jnp.int32(0), KEY)
    assert not bool(state.done) and int(state.step_count) == 0
    np.testing.assert_array_equal(state.inner, [0, 0])
