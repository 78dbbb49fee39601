"""navix environments (``env=navix:<id>``, e.g. ``navix:Navix-Empty-5x5-v0``) behind the contract.

navix is timestep-based: ``env.reset(key) -> Timestep`` and ``env.step(timestep, action)``, which
resets a finished episode by itself. The adapter keeps navix's ``State`` (which holds its own PRNG
key) in ``State.inner`` and calls ``env._step`` on a ``Timestep`` rebuilt from it (no auto-reset):
``step_type == TERMINATION`` is ``terminated``; the time limit (navix's ``max_steps``, 100 by
default in ``navix.make``) is offzero's truncation (``core.finish_step``), at the same step as
navix's ``TRUNCATION``. navix's rendering cache is dropped (the symbolic observation does not use
it). Every action of navix's action set (MiniGrid's seven: turn left, turn right, forward, pick
up, drop, toggle, done) is legal; the observation is navix's, as float32 (symbolic: ``[H, W, 3]``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from offzero.envs.adapters.common import like, start_state
from offzero.envs.core import State, check_action, check_state, finish_step

TERMINATION = 2  # navix.environments.environment.StepType.TERMINATION


class NavixEnv:
    """A navix env. ``State.inner`` is the tuple of leaves of navix's ``State`` (grid, entities,
    key; the cache dropped): navix's entity classes define an array ``__eq__``, which pytree
    comparisons cannot use, so the adapter keeps the structure (``self.treedef``) to itself."""

    num_players = 1

    def __init__(self, game: str, max_steps: int | None = None):
        import navix

        if game not in navix.registry():
            raise ValueError(f"env=navix:{game} is not a navix environment; allowed: "
                             + ", ".join(sorted(navix.registry())))
        self.game = game
        self.env = navix.make(game, **({} if max_steps is None else {"max_steps": max_steps}))
        self.name = f"navix:{game}"
        self.num_actions = len(self.env.action_set)
        self.max_episode_steps = int(self.env.max_steps)
        key = jax.ShapeDtypeStruct((2,), jnp.uint32)
        with jax.numpy_rank_promotion("allow"):
            start = jax.eval_shape(self.env.reset, key)
        self.observation_shape = tuple(int(d) for d in start.observation.shape)
        self.treedef = jax.tree.structure(start.state.replace(cache=None))

    def __repr__(self) -> str:
        return f"NavixEnv({self.game!r})"

    def _leaves(self, navix_state) -> tuple:
        return tuple(jax.tree.leaves(navix_state.replace(cache=None)))

    def reset(self, key: jax.Array) -> State:
        """navix's ``reset``."""
        with jax.numpy_rank_promotion("allow"):  # navix's own code broadcasts ranks implicitly
            ts = self.env.reset(key)
        legal = jnp.ones((self.num_actions,), jnp.bool_)
        return start_state(ts.observation, legal, 0, self._leaves(ts.state))

    def step(self, state: State, action: jax.Array) -> State:
        """navix's ``_step`` (no auto-reset) from the state kept in ``State.inner``."""
        from navix.environments.environment import Timestep

        action = check_action(self, action)
        check_state(self, state)
        inner = jax.tree.unflatten(self.treedef, [jnp.asarray(x) for x in state.inner])
        ts = Timestep(t=state.step_count, observation=state.observation, action=action,
                      reward=state.reward, step_type=jnp.zeros((), jnp.int32), state=inner,
                      info={})
        with jax.numpy_rank_promotion("allow"):
            nts = self.env._step(ts, action)
        new = state.replace(
            observation=jnp.asarray(nts.observation, jnp.float32),
            reward=jnp.asarray(nts.reward, jnp.float32),
            terminated=nts.step_type == TERMINATION,
            inner=like(self._leaves(nts.state), state.inner),
        )
        return finish_step(self, state, action, new)


ADAPTER = NavixEnv
