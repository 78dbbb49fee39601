"""Cartpole parity with gymnasium's CartPole-v1 (someone else's reference implementation)."""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from offzero.envs import Cartpole

EPISODES = 200
T = 500


def _our_rollouts(x0: np.ndarray, actions: np.ndarray):
    """Our env from gym's start states under fixed actions: per-step states/flags ``[E, T]``."""
    env = Cartpole()

    def episode(x, acts):
        def body(state, a):
            nxt = env.step(state, a)
            return nxt, (nxt.observation, nxt.reward, nxt.terminated, nxt.truncated)

        return jax.lax.scan(body, env.state_from(x), acts)[1]

    return jax.device_get(jax.jit(jax.vmap(episode))(jnp.asarray(x0), jnp.asarray(actions)))


def _pd(s) -> int:
    x, x_dot, theta, theta_dot = s
    return int(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0)


def test_random_actions_match_gymnasium():
    gym_env = gymnasium.make("CartPole-v1")
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 2, size=(EPISODES, T)).astype(np.int32)
    x0 = np.zeros((EPISODES, 4), np.float32)
    gym_states, gym_ends = [], []
    for e in range(EPISODES):
        gym_env.reset(seed=e)
        x0[e] = gym_env.unwrapped.state
        states = []
        for t in range(T):
            _, reward, terminated, truncated, _ = gym_env.step(int(actions[e, t]))
            assert reward == 1.0
            states.append(np.array(gym_env.unwrapped.state))
            if terminated or truncated:
                break
        assert terminated and not truncated  # random play never balances for 500 steps
        gym_states.append(np.stack(states))
        gym_ends.append(t)

    ours, rewards, terminated, truncated = _our_rollouts(x0, actions)
    for e in range(EPISODES):
        end = gym_ends[e]
        first_done = int(np.argmax(terminated[e] | truncated[e]))
        assert first_done == end, f"episode {e}: ours ends at {first_done}, gym at {end}"
        assert terminated[e, end] and not truncated[e].any()
        np.testing.assert_allclose(ours[e, : end + 1], gym_states[e], atol=1e-4, rtol=0)
        np.testing.assert_array_equal(rewards[e, : end + 1], 1.0)  # the failing step included
        np.testing.assert_array_equal(rewards[e, end + 1:], 0.0)  # absorbing afterwards
        np.testing.assert_array_equal(ours[e, end:], np.broadcast_to(ours[e, end], ours[e, end:].shape))


def test_balancing_controller_truncates_at_500_in_both():
    env = Cartpole()
    gym_env = gymnasium.make("CartPole-v1")
    starts, gym_lengths = [], []
    for seed in range(5):
        gym_env.reset(seed=seed)
        starts.append(np.array(gym_env.unwrapped.state, np.float32))
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = gym_env.step(_pd(gym_env.unwrapped.state))
            steps, done = steps + 1, terminated or truncated
        assert truncated and not terminated
        gym_lengths.append(steps)
    assert gym_lengths == [500] * 5

    def episode(x):
        def body(state, _):
            x, x_dot, theta, theta_dot = (state.observation[i] for i in range(4))
            a = (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(jnp.int32)
            nxt = env.step(state, a)
            return nxt, nxt.reward

        final, rewards = jax.lax.scan(body, env.state_from(x), None, length=T + 5)
        return final, rewards

    final, rewards = jax.jit(jax.vmap(episode))(jnp.asarray(np.stack(starts)))
    np.testing.assert_array_equal(final.step_count, T)
    assert bool(final.truncated.all()) and not bool(final.terminated.any())
    np.testing.assert_array_equal(rewards.sum(axis=1), float(T))
