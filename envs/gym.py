"""Gymnasium wrappers over the JAX envs, registered as ``offzero/...`` ids.

* ``offzero/CartPole-v1``: ``Cartpole``; Box(4) float32 observations, Discrete(2).
* ``offzero/MiniGrid-v0``: ``MiniGrid(n)`` (kwarg ``n``, default 3); Box(n*n) in [0, 1].
* ``offzero/TicTacToe-v0``: ``TicTacToe`` against a built-in opponent (kwarg ``opponent`` in
  {"expert", "random", "minimax"}, default "expert"; kwarg ``agent_player`` 0 or 1, default 0).
  The agent plays one side; the opponent replies inside ``step`` (and opens inside ``reset`` when
  ``agent_player = 1``). Reward convention (agent's view): +20 when the agent completes a line,
  -20 when the opponent does, 0 otherwise (draws, ongoing play). An occupied cell ends the
  episode with reward 0 and ``info["illegal_action"] = True`` (the core contract).

Every ``step``/``reset`` returns numpy data and ``info["action_mask"]`` (``[num_actions]`` int8).
Seeding: ``reset(seed=...)`` seeds ``self.np_random``, from which each reset draws the JAX key, so
a seeded reset followed by unseeded ones is reproducible. Truncation is done by the JAX env itself
(no ``TimeLimit``). Jitted reset/step functions are cached per configuration at module level, so
instances with the same configuration share one compilation.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from offzero.envs import cartpole
from offzero.envs.cartpole import Cartpole
from offzero.envs.core import Env, State
from offzero.envs.minigrid import MiniGrid, validate_size
from offzero.envs.opponents import get_opponent
from offzero.envs.tictactoe import TicTacToe

GYM_IDS = ("offzero/CartPole-v1", "offzero/MiniGrid-v0", "offzero/TicTacToe-v0")


@functools.cache
def _single_player_env(name: str, n: int | None = None) -> Env:
    return Cartpole() if name == "cartpole" else MiniGrid(n)


@functools.cache
def _single_player_fns(env: Env):
    """Jitted ``reset(key) -> State`` and ``step(state, action, key) -> (State, reward)``."""

    def step(state: State, action: jax.Array, key: jax.Array):
        del key
        state = env.step(state, action)
        return state, state.reward

    return jax.jit(env.reset), jax.jit(step)


@functools.cache
def _tictactoe_fns(opponent: str, agent_player: int):
    """Jitted reset/step of TicTacToe with ``opponent`` replying for ``1 - agent_player``."""
    env, policy = TicTacToe(), get_opponent(opponent)

    def opponent_move(state: State, key: jax.Array) -> State:
        moved = env.step(state, policy(state, key))
        turn = ~state.done & (state.current_player != agent_player)
        return jax.tree.map(lambda a, b: jnp.where(turn, a, b), moved, state)

    def reset(key: jax.Array) -> State:
        first, second = jax.random.split(key)
        return opponent_move(env.reset(first), second)

    def step(state: State, action: jax.Array, key: jax.Array):
        mine = env.step(state, action)
        theirs = opponent_move(mine, key)
        replied = theirs.step_count > mine.step_count
        reward = mine.reward - jnp.where(replied, theirs.reward, 0.0)
        return theirs, reward

    return jax.jit(reset), jax.jit(step)


class _JaxEnv(gymnasium.Env):
    """A gymnasium view of one JAX env state; subclasses set spaces and jitted fns."""

    metadata = {"render_modes": []}

    def __init__(self, env: Env, fns: tuple[Any, Any], observation_space: spaces.Box):
        self.jax_env = env
        self._reset_fn, self._step_fn = fns
        self.observation_space = observation_space
        self.action_space = spaces.Discrete(env.num_actions)
        self._state: State | None = None

    def _key(self) -> jax.Array:
        return jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))

    def _info(self) -> dict[str, Any]:
        state = self._state
        return {
            "action_mask": np.asarray(state.legal_action_mask, np.int8),
            "illegal_action": bool(state.illegal_action),
            "current_player": int(state.current_player),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._state = self._reset_fn(self._key())
        return np.asarray(self._state.observation), self._info()

    def step(self, action: Any):
        if self._state is None:
            raise RuntimeError(f"{self.jax_env.name}: call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"{self.jax_env.name}: action {action!r} not in {self.action_space}")
        self._state, reward = self._step_fn(self._state, np.int32(action), self._key())
        state = self._state
        return (
            np.asarray(state.observation),
            float(reward),
            bool(state.terminated),
            bool(state.truncated),
            self._info(),
        )


class CartPoleGymEnv(_JaxEnv):
    """``offzero/CartPole-v1``: gymnasium CartPole-v1 semantics on the JAX ``Cartpole``."""

    def __init__(self):
        env = _single_player_env("cartpole")
        high = np.array(
            [cartpole.X_THRESHOLD * 2, np.finfo(np.float32).max,
             cartpole.THETA_THRESHOLD * 2, np.finfo(np.float32).max],
            dtype=np.float32,
        )
        super().__init__(env, _single_player_fns(env), spaces.Box(-high, high, dtype=np.float32))


class MiniGridGymEnv(_JaxEnv):
    """``offzero/MiniGrid-v0``: ``MiniGrid(n)`` with one-hot Box(n*n) observations."""

    def __init__(self, n: int = 3):
        env = _single_player_env("minigrid", validate_size(n))
        box = spaces.Box(0.0, 1.0, env.observation_shape, dtype=np.float32)
        super().__init__(env, _single_player_fns(env), box)


class TicTacToeGymEnv(_JaxEnv):
    """``offzero/TicTacToe-v0``: the agent plays ``agent_player`` against ``opponent``."""

    def __init__(self, opponent: str = "expert", agent_player: int = 0):
        get_opponent(opponent)  # ValueError for unknown names
        if agent_player not in (0, 1) or isinstance(agent_player, bool):
            raise ValueError(f"tictactoe: agent_player must be 0 or 1, got {agent_player!r}")
        self.opponent, self.agent_player = opponent, int(agent_player)
        box = spaces.Box(-1.0, 1.0, TicTacToe.observation_shape, dtype=np.float32)
        super().__init__(TicTacToe(), _tictactoe_fns(opponent, int(agent_player)), box)


def register_envs() -> None:
    """Registers the ``offzero/...`` gymnasium ids (idempotent)."""
    entries = {
        "offzero/CartPole-v1": ("CartPoleGymEnv", {}),
        "offzero/MiniGrid-v0": ("MiniGridGymEnv", {"n": 3}),
        "offzero/TicTacToe-v0": ("TicTacToeGymEnv", {"opponent": "expert", "agent_player": 0}),
    }
    for env_id, (cls, kwargs) in entries.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"{__name__}:{cls}", kwargs=kwargs)


register_envs()  # importing this module is the explicit use that registers the ids
