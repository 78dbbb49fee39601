"""The environment contract shared by every offzero environment.

An environment is a Python object with static attributes and two pure functions:

    state = env.reset(key)            # key: PRNGKey
    state = env.step(state, action)   # action: int32 scalar in [0, num_actions)

Both are jit- and vmap-able, use no Python control flow on traced values and no host callbacks.
``State`` is a pytree; because it is a value, cloning an environment is just keeping a reference
to a state, and replaying actions on the clone is a ``lax.scan`` over ``env.step``.

Conventions every env follows:

* ``reward`` is the reward of the last step, to the player who made that step.
* A step from a finished state (``terminated | truncated``) returns the state unchanged with
  ``reward = 0`` (absorbing). There is no auto-reset inside an env; see ``AutoReset``.
* ``truncated`` is set when ``step_count`` reaches ``max_episode_steps`` without termination.
* An action outside ``[0, num_actions)`` or outside ``legal_action_mask`` is *illegal*. When the
  action is a concrete Python/numpy value out of range, ``step`` raises ``ValueError``. Under
  ``jit`` it cannot raise, so an illegal action leaves the game as it was, ends the episode
  (``terminated = True``) with ``reward = 0`` and sets ``illegal_action = True``: callers can always
  detect it, and no state is silently corrupted.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class State:
    """State of one environment. Leading batch axes appear when vmapped.

    Attributes:
      observation: ``[*observation_shape]`` float32, what the agent sees now.
      reward: ``[]`` float32, reward of the last step to the player who made it.
      terminated: ``[]`` bool, the game ended by its rules (or by an illegal action).
      truncated: ``[]`` bool, the step limit was reached first.
      legal_action_mask: ``[num_actions]`` bool, actions legal for ``current_player``.
      current_player: ``[]`` int32, the player to move now (always 0 for one-player games).
      step_count: ``[]`` int32, moves made since reset.
      illegal_action: ``[]`` bool, the episode ended because an illegal action was played.
      inner: env-specific pytree (physics state, board, position, ...).
    """

    observation: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    legal_action_mask: jax.Array
    current_player: jax.Array
    step_count: jax.Array
    illegal_action: jax.Array
    inner: Any

    @property
    def done(self) -> jax.Array:
        return jnp.logical_or(self.terminated, self.truncated)


class Env(Protocol):
    """What an offzero environment provides (static attributes plus pure functions)."""

    name: str
    num_actions: int
    observation_shape: tuple[int, ...]
    num_players: int
    max_episode_steps: int

    def reset(self, key: jax.Array) -> State: ...

    def step(self, state: State, action: jax.Array) -> State: ...


def check_action(env: Env, action: Any) -> jax.Array:
    """Validates dtype, shape and (when concrete) range of ``action``; returns it as int32.

    Raises ``TypeError``/``ValueError`` at trace time for a wrong dtype or shape, and
    ``ValueError`` for a concrete out-of-range value.
    """
    dtype = jnp.result_type(action)
    if not jnp.issubdtype(dtype, jnp.integer):
        raise TypeError(f"{env.name}: action must be an integer, got dtype {dtype}")
    if jnp.shape(action) != ():
        raise ValueError(
            f"{env.name}: action must be a scalar (vmap for batches), got shape {jnp.shape(action)}"
        )
    if not isinstance(action, jax.core.Tracer):
        value = int(np.asarray(action))
        if not 0 <= value < env.num_actions:
            raise ValueError(
                f"{env.name}: action {value} out of range [0, {env.num_actions})"
            )
    return jnp.asarray(action, jnp.int32)


def check_state(env: Env, state: State) -> None:
    """Raises ``ValueError`` at trace time if ``state`` is not one unbatched state of ``env``.

    Catches the common mistake of passing a batch of states to an un-vmapped ``step``.
    """
    shape = tuple(jnp.shape(state.observation))
    if shape != tuple(env.observation_shape):
        raise ValueError(
            f"{env.name}: state.observation has shape {shape}, expected "
            f"{tuple(env.observation_shape)} (vmap env.step for batches of states)"
        )
    if jnp.shape(state.reward) != ():
        raise ValueError(f"{env.name}: state.reward must be a scalar, got {jnp.shape(state.reward)}")


def finish_step(env: Env, state: State, action: jax.Array, new: State) -> State:
    """Applies the shared step rules around an env's raw transition ``new``.

    ``new`` is the env's own successor of ``state`` under ``action`` assuming the action is legal
    and the state not finished. This function makes finished states absorbing, turns illegal
    actions into a detectable terminal no-op, counts steps and sets truncation.

    Outcomes, in priority order:
      * ``state`` finished: ``state`` unchanged, ``reward = 0``.
      * ``action`` illegal: ``state`` unchanged except ``reward = 0``, ``terminated = True``,
        ``illegal_action = True``.
      * otherwise: ``new`` with ``step_count + 1`` and ``truncated`` set at the step limit.
    """
    in_range = (action >= 0) & (action < env.num_actions)
    # A gather, not a one-hot compare: it is materialised once per env, whereas XLA would
    # re-derive a compare chain inside every output fusion (2x slower for TicTacToe under vmap).
    legal = in_range & state.legal_action_mask[jnp.clip(action, 0, env.num_actions - 1)]
    finished = state.done
    advance = legal & ~finished
    made_illegal = ~legal & ~finished
    step_count = state.step_count + 1
    truncated = (step_count >= env.max_episode_steps) & ~new.terminated
    stepped = new.replace(step_count=step_count, truncated=truncated)
    # One select per leaf (the old state is kept both when finished and when illegal).
    out = jax.tree.map(lambda a, b: jnp.where(advance, a, b), stepped, state)
    return out.replace(
        reward=jnp.where(advance, new.reward, jnp.zeros_like(state.reward)),
        terminated=jnp.where(advance, new.terminated, state.terminated | made_illegal),
        illegal_action=state.illegal_action | made_illegal,
    )


def restart_finished(env: Env, key: jax.Array, done: jax.Array, state: State) -> State:
    """The batch ``state [n]`` with each game where ``done [n]`` replaced by a fresh one
    (``env.reset`` on ``jax.random.split(key, n)``): how self-play and the test lanes start a new
    game in the slot of a finished one."""
    n = done.shape[0]
    fresh = jax.vmap(env.reset)(jax.random.split(key, n))
    return jax.tree.map(
        lambda f, s: jnp.where(done.reshape((n,) + (1,) * (s.ndim - 1)), f, s), fresh, state)


class AutoReset:
    """Wraps an env so that stepping a finished state starts a new episode.

    ``step(state, action, key)`` returns the successor of ``state``; if ``state`` was already
    finished, it returns ``env.reset(key)`` instead (the action is ignored). The final state of an
    episode is therefore visible to the caller for exactly one step, which is what self-play needs
    to store the last reward.

    ``step_from(state, action, fresh)`` is the same with the new episode's start state given:
    callers that batch many envs can draw start states less often than every step (resets are
    the most expensive part of a vmapped Cartpole step), see ``experiments/bench_sections/envs.py``.
    """

    def __init__(self, env: Env):
        self.env = env
        for attr in ("name", "num_actions", "observation_shape", "num_players",
                     "max_episode_steps"):
            setattr(self, attr, getattr(env, attr))

    def reset(self, key: jax.Array) -> State:
        return self.env.reset(key)

    def step(self, state: State, action: jax.Array, key: jax.Array) -> State:
        return self.step_from(state, action, self.env.reset(key))

    def step_from(self, state: State, action: jax.Array, fresh: State) -> State:
        nxt = self.env.step(state, action)
        return jax.tree.map(lambda a, b: jnp.where(state.done, a, b), fresh, nxt)
