"""gymnax environments (``env=gymnax:<id>``) behind the offzero env contract.

gymnax's ``env.step(key, state, action, params)`` resets a finished episode by itself; the adapter
calls ``env.step_env`` instead, which neither resets nor applies the time limit (gymnax's docs), so
``terminated`` is the env's own end and offzero truncates at ``params.max_steps_in_episode``
(``core.finish_step``), as gymnax's ``step`` would. The PRNG key gymnax's transitions take is
kept in ``State.inner`` and split at every step, so ``step`` is a pure function of
``(state, action)``. Every action is legal (gymnax has no action masks); only discrete action
spaces are accepted. The observation is gymnax's, as float32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from offzero.envs.adapters.common import like, start_state
from offzero.envs.core import State, check_action, check_state, finish_step

DEFAULT_MAX_STEPS = 1000  # for an env whose params have no max_steps_in_episode


class GymnaxEnv:
    """A gymnax env. ``State.inner`` is ``{"env": gymnax state, "key": PRNG key}``."""

    num_players = 1

    def __init__(self, game: str, **env_kwargs):
        import gymnax
        from gymnax.environments import spaces

        if game not in gymnax.registered_envs:
            raise ValueError(f"env=gymnax:{game} is not a gymnax environment; allowed: "
                             + ", ".join(gymnax.registered_envs))
        self.game = game
        self.env, self.params = gymnax.make(game, **env_kwargs)
        space = self.env.action_space(self.params)
        if not isinstance(space, spaces.Discrete):
            raise ValueError(f"env=gymnax:{game} has a {type(space).__name__} action space; "
                             "offzero's search needs a discrete one")
        self.name = f"gymnax:{game}"
        self.num_actions = int(space.n)
        key = jax.ShapeDtypeStruct((2,), jnp.uint32)
        obs, _ = jax.eval_shape(self.env.reset_env, key, self.params)
        self.observation_shape = tuple(int(d) for d in obs.shape)
        self.max_episode_steps = int(getattr(self.params, "max_steps_in_episode", DEFAULT_MAX_STEPS))

    def __repr__(self) -> str:
        return f"GymnaxEnv({self.game!r})"

    def reset(self, key: jax.Array) -> State:
        """gymnax's ``reset_env``; the rest of ``key`` seeds the transitions."""
        k_reset, k_step = jax.random.split(key)
        obs, s = self.env.reset_env(k_reset, self.params)
        legal = jnp.ones((self.num_actions,), jnp.bool_)
        return start_state(obs, legal, 0, {"env": s, "key": k_step})

    def step(self, state: State, action: jax.Array) -> State:
        """gymnax's ``step_env`` (no auto-reset) with the key kept in the state."""
        action = check_action(self, action)
        check_state(self, state)
        inner = jax.tree.map(jnp.asarray, state.inner)  # host (numpy) states too
        key, k_step = jax.random.split(inner["key"])
        obs, s, reward, terminated, _ = self.env.step_env(k_step, inner["env"], action, self.params)
        new = state.replace(
            observation=jnp.asarray(obs, jnp.float32).reshape(self.observation_shape),
            reward=jnp.asarray(reward, jnp.float32).reshape(()),
            terminated=jnp.asarray(terminated, jnp.bool_).reshape(()),
            inner=like({"env": s, "key": key}, inner),
        )
        return finish_step(self, state, action, new)


ADAPTER = GymnaxEnv
