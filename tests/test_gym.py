"""The gymnasium wrappers: registration, env_checker, spaces, seeding, TicTacToe rewards."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import offzero.envs  # noqa: F401  (registers the ids)
from offzero.envs.gym import GYM_IDS, register_envs


@pytest.mark.parametrize(
    "env_id, kwargs",
    [("offzero/CartPole-v1", {}), ("offzero/MiniGrid-v0", {"n": 4}),
     ("offzero/TicTacToe-v0", {"opponent": "expert"}),
     ("offzero/TicTacToe-v0", {"opponent": "minimax", "agent_player": 1})],
)
def test_gymnasium_env_checker_passes(env_id, kwargs):
    env = gymnasium.make(env_id, **kwargs)
    gym_check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert info["action_mask"].dtype == np.int8
    assert info["action_mask"].shape == (env.action_space.n,)


def test_registration_is_idempotent_and_instances_share_one_jitted_step():
    register_envs()
    register_envs()
    assert all(env_id in gymnasium.registry for env_id in GYM_IDS)
    a, b = (gymnasium.make("offzero/TicTacToe-v0", opponent="random").unwrapped for _ in range(2))
    assert a._step_fn is b._step_fn  # cached at module level: compiled once per configuration
    c = gymnasium.make("offzero/TicTacToe-v0", opponent="minimax").unwrapped
    assert c._step_fn is not a._step_fn


def test_cartpole_wrapper_matches_gymnasium():
    ours, ref = gymnasium.make("offzero/CartPole-v1"), gymnasium.make("CartPole-v1")
    rng = np.random.default_rng(0)
    for seed in range(10):
        ours.reset(seed=seed)
        ref.reset(seed=seed)
        ours.unwrapped._state = ours.unwrapped.jax_env.state_from(ref.unwrapped.state)
        done = False
        while not done:
            action = int(rng.integers(2))
            obs, reward, terminated, truncated, info = ours.step(action)
            obs_ref, reward_ref, terminated_ref, truncated_ref, _ = ref.step(action)
            np.testing.assert_allclose(obs, obs_ref, atol=1e-4)
            assert (reward, terminated, truncated) == (reward_ref, terminated_ref, truncated_ref)
            np.testing.assert_array_equal(info["action_mask"], [1, 1])
            done = terminated or truncated


def test_cartpole_wrapper_truncates_at_500():
    env = gymnasium.make("offzero/CartPole-v1")
    obs, _ = env.reset(seed=0)
    for t in range(1, 501):
        x, x_dot, theta, theta_dot = obs
        obs, reward, terminated, truncated, _ = env.step(
            int(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0))
        assert reward == 1.0 and not terminated
        assert truncated == (t == 500)


def test_seeding_is_reproducible():
    env = gymnasium.make("offzero/CartPole-v1")
    a = [env.reset(seed=3)[0], env.reset()[0]]
    b = [env.reset(seed=3)[0], env.reset()[0]]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], env.reset(seed=4)[0])


def test_minigrid_wrapper_reaches_the_goal():
    env = gymnasium.make("offzero/MiniGrid-v0", n=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9,) and obs[0] == 1.0
    rewards = [env.step(a)[1] for a in [0, 0, 1]]
    obs, reward, terminated, truncated, _ = env.step(1)
    assert rewards == [0.0, 0.0, 0.0] and reward == 10.0 and terminated and not truncated
    assert obs[8] == 1.0


def test_tictactoe_rewards_are_from_the_agents_view():
    # Against a random opponent, an agent that always takes an immediate win or plays the first
    # legal cell: every episode's total reward is +20, -20 or 0, matching who completed a line.
    env = gymnasium.make("offzero/TicTacToe-v0", opponent="random", agent_player=1)
    outcomes = set()
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        assert obs[2, 0, 0] == -1.0  # the opponent (X) opened; the agent plays O
        assert info["action_mask"].sum() == 8
        done, total = False, 0.0
        while not done:
            action = int(np.flatnonzero(info["action_mask"])[0])
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            done = terminated or truncated
        board = obs[0] - obs[1]
        lines = np.concatenate([board.sum(0), board.sum(1), [np.trace(board)],
                                [np.trace(board[:, ::-1])]])
        expected = 20.0 if (lines == -3).any() else (-20.0 if (lines == 3).any() else 0.0)
        assert total == expected, (seed, board, total)
        outcomes.add(total)
    assert outcomes >= {20.0, -20.0}


def test_tictactoe_wrapper_illegal_move_and_bad_kwargs():
    env = gymnasium.make("offzero/TicTacToe-v0", opponent="random")
    _, info = env.reset(seed=1)
    assert info["action_mask"].all()  # the agent moves first on an empty board
    obs, reward, terminated, _, info = env.step(4)
    assert not terminated and info["action_mask"].sum() == 7  # agent and opponent moved
    again, reward, terminated, truncated, info = env.step(4)  # the centre is the agent's
    assert terminated and not truncated and reward == 0.0 and info["illegal_action"]
    np.testing.assert_array_equal(again, obs)  # board unchanged
    with pytest.raises(ValueError, match="expert"):
        gymnasium.make("offzero/TicTacToe-v0", opponent="nobody")
    with pytest.raises(ValueError, match="agent_player"):
        gymnasium.make("offzero/TicTacToe-v0", agent_player=2)
    with pytest.raises(ValueError, match="not in"):
        cartpole = gymnasium.make("offzero/CartPole-v1")
        cartpole.reset(seed=0)
        cartpole.unwrapped.step(2)
