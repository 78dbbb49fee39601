"""``check_env`` passes on every env and fails on deliberately broken ones."""

import jax
import jax.numpy as jnp
import pytest

from offzero.envs import MiniGrid, check_env, make
from offzero.envs.core import check_action, finish_step


@pytest.mark.parametrize(
    "name, kwargs",
    [("cartpole", {}), ("minigrid", {"n": 2}), ("minigrid", {"n": 3}), ("minigrid", {"n": 6}),
     ("tictactoe", {})],
)
def test_check_env_passes(name, kwargs):
    check_env(make(name, **kwargs), jax.random.PRNGKey(1))


class _NotAbsorbing(MiniGrid):
    """Keeps paying the goal reward after the episode ended."""

    def step(self, state, action):
        out = super().step(state, action)
        return out.replace(reward=jnp.where(state.terminated, 10.0, out.reward))


class _Float64ishObservation(MiniGrid):
    """Returns int32 observations instead of float32."""

    def reset(self, key):
        state = super().reset(key)
        return state.replace(observation=state.observation.astype(jnp.int32))

    def step(self, state, action):
        out = super().step(state, action)
        return out.replace(observation=out.observation.astype(jnp.int32))


class _IgnoresMask(MiniGrid):
    """Claims action 1 is illegal in its mask but steps it as if it were legal."""

    def reset(self, key):
        state = super().reset(key)
        return state.replace(legal_action_mask=jnp.array([True, False]))

    def step(self, state, action):
        action = check_action(self, action)
        pos = jnp.minimum(state.inner + jnp.stack([action == 0, action == 1]), self.n - 1)
        new = state.replace(inner=pos, observation=self._observe(pos))
        out = finish_step(self, state.replace(legal_action_mask=jnp.array([True, True])),
                          action, new)
        return out.replace(legal_action_mask=jnp.array([True, False]))


class _WrongTruncation(MiniGrid):
    """Never truncates."""

    def step(self, state, action):
        return super().step(state, action).replace(truncated=jnp.zeros((), jnp.bool_))


class _WeakReset(MiniGrid):
    """Resets with a weakly typed reward, so reset and step states have different types."""

    def reset(self, key):
        return super().reset(key).replace(reward=jnp.asarray(0.0))


@pytest.mark.parametrize(
    "broken, match",
    [
        (_NotAbsorbing(3), "not absorbing"),
        (_Float64ishObservation(3), "observation has dtype int32"),
        (_IgnoresMask(3), "illegal"),
        (_WrongTruncation(3), "truncated|exceeds max_episode_steps"),
        (_WeakReset(3), "weak types"),
    ],
)
def test_check_env_fails_on_broken_envs(broken, match):
    with pytest.raises(AssertionError, match=match):
        check_env(broken, jax.random.PRNGKey(1))


def test_check_env_detects_wrong_stochastic_claim():
    env = MiniGrid(3)
    env.stochastic_reset = True  # but its reset ignores the key
    with pytest.raises(AssertionError, match="stochastic_reset"):
        check_env(env, jax.random.PRNGKey(1))
