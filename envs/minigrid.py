"""MiniGrid(n): the paper's "MiniGrid", muzero-general's ``simple_grid``
(docs/decisions.md, "MiniGrid episode length and wall moves").

An agent starts in the top-left cell (0, 0) of an n x n grid and must reach (n-1, n-1).
Action 0 = Down (row + 1), action 1 = Right (col + 1). A move into the wall is a no-op, and both
actions are always legal (as in the original, whose ``legal_actions`` is always [0, 1]). Reaching
the goal gives reward 10 and terminates; the episode is truncated after 2n moves, so there are 2
moves of slack over the shortest path of 2n - 2. Reset is deterministic (the key is unused).
"""

from __future__ import annotations

import numbers

import jax
import jax.numpy as jnp

from offzero.envs.core import State, check_action, check_state, finish_step

GOAL_REWARD = 10.0


def validate_size(n: object) -> int:
    """Returns ``n`` as an int, or raises ``ValueError`` unless it is an integer >= 2."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 2:
        raise ValueError(f"minigrid: n must be an integer >= 2 (e.g. 3, 4, 5, 6), got {n!r}")
    return int(n)


class MiniGrid:
    """MiniGrid(n), ``n`` static (it sets shapes). ``State.inner`` is the position ``[2]`` int32
    ``(row, col)``; the observation is its one-hot ``[n*n]`` float32, row-major."""

    name = "minigrid"
    num_actions = 2
    num_players = 1
    stochastic_reset = False

    def __init__(self, n: int = 3):
        self.n = validate_size(n)
        self.observation_shape = (self.n * self.n,)
        self.max_episode_steps = 2 * self.n

    def __repr__(self) -> str:
        return f"MiniGrid(n={self.n})"

    def _observe(self, pos: jax.Array) -> jax.Array:
        cell = pos[0] * self.n + pos[1]
        return (jnp.arange(self.n * self.n) == cell).astype(jnp.float32)

    def reset(self, key: jax.Array) -> State:
        """The start state at (0, 0); ``key`` is accepted for the contract and unused."""
        del key
        pos = jnp.zeros((2,), jnp.int32)
        return State(
            observation=self._observe(pos),
            reward=jnp.zeros((), jnp.float32),
            terminated=jnp.zeros((), jnp.bool_),
            truncated=jnp.zeros((), jnp.bool_),
            legal_action_mask=jnp.ones((2,), jnp.bool_),
            current_player=jnp.zeros((), jnp.int32),
            step_count=jnp.zeros((), jnp.int32),
            illegal_action=jnp.zeros((), jnp.bool_),
            inner=pos,
        )

    def step(self, state: State, action: jax.Array) -> State:
        """Moves down (0) or right (1), staying put at the wall; reward 10 at the goal."""
        action = check_action(self, action)
        check_state(self, state)
        move = jnp.stack([action == 0, action == 1]).astype(jnp.int32)
        pos = jnp.minimum(state.inner + move, self.n - 1)
        at_goal = (pos[0] == self.n - 1) & (pos[1] == self.n - 1)
        new = state.replace(
            observation=self._observe(pos),
            inner=pos,
            reward=jnp.where(at_goal, GOAL_REWARD, 0.0).astype(jnp.float32),
            terminated=at_goal,
        )
        return finish_step(self, state, action, new)
