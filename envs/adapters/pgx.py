"""pgx games (``env=pgx:<id>``) behind the offzero env contract.

pgx (``pgx.make(id)``, v2 API: ``init(key)``, ``step(state, action, key)``) keeps per-player
rewards (``rewards[i]`` to player ``i``), a legal-action mask, ``terminated``/``truncated`` and
``current_player``. The adapter maps them onto ``offzero.envs.core.State``:

* players: pgx draws at ``init`` which of its player ids moves first; offzero's player 0 is the
  *first mover* (as in offzero's TicTacToe and muzero-general's games), so
  ``current_player = (pgx current_player - first mover) mod num_players``.
* reward: ``rewards[player who moved]`` of the new state (pgx gives +1 / -1 at the end of a won
  game, 0 for a draw and along the game).
* observation: pgx's ``observation`` (for the player to move) as float32, e.g. ``[6, 7, 2]``
  for connect_four; MuZero's fully connected net flattens it.
* illegal actions and finished states follow ``core.finish_step`` (pgx's own rule, a loss for
  the player who played the illegal move, is not used), so a finished state absorbs.
* the PRNG key of pgx's stochastic steps (2048's new tiles, backgammon's dice) is kept in
  ``State.inner`` and split at every step, so ``step`` is a pure function of ``(state, action)``.
* the step limit is the game's own (``offzero.envs.adapters.PGX_GAMES``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from offzero.envs.adapters import PGX_GAMES
from offzero.envs.adapters.common import like, start_state
from offzero.envs.core import State, check_action, check_state, finish_step


class PgxEnv:
    """A pgx game. ``State.inner`` is ``{"pgx": pgx state, "key": PRNG key, "first": first mover}``."""

    def __init__(self, game: str, max_episode_steps: int | None = None):
        import pgx

        if game not in PGX_GAMES:
            raise ValueError(f"pgx game {game!r} is not supported; allowed: {', '.join(PGX_GAMES)}")
        self.game = game
        self.env = pgx.make(game)
        players, limit = PGX_GAMES[game]
        self.name = f"pgx:{game}"
        self.num_actions = int(self.env.num_actions)
        self.observation_shape = tuple(int(d) for d in self.env.observation_shape)
        self.num_players = players
        self.max_episode_steps = int(limit if max_episode_steps is None else max_episode_steps)

    def __repr__(self) -> str:
        return f"PgxEnv({self.game!r})"

    def _player(self, pgx_state, first: jax.Array) -> jax.Array:
        return jnp.remainder(pgx_state.current_player - first, self.num_players).astype(jnp.int32)

    def reset(self, key: jax.Array) -> State:
        """pgx's ``init``; the rest of ``key`` seeds the game's chance events."""
        k_init, k_step = jax.random.split(key)
        s = self.env.init(k_init)
        first = s.current_player
        inner = {"pgx": s, "key": k_step, "first": first}
        return start_state(s.observation, s.legal_action_mask, self._player(s, first), inner)

    def step(self, state: State, action: jax.Array) -> State:
        """pgx's ``step`` with the key kept in the state; reward to the player who moved."""
        action = check_action(self, action)
        check_state(self, state)
        inner = jax.tree.map(jnp.asarray, state.inner)  # host (numpy) states too
        key, k_step = jax.random.split(inner["key"])
        s = self.env.step(inner["pgx"], action, k_step)
        mover = inner["pgx"].current_player
        new = state.replace(
            observation=s.observation.astype(jnp.float32),
            reward=s.rewards[mover].astype(jnp.float32),
            terminated=s.terminated | s.truncated,
            legal_action_mask=s.legal_action_mask,
            current_player=self._player(s, inner["first"]),
            inner=like({"pgx": s, "key": key, "first": inner["first"]}, inner),
        )
        return finish_step(self, state, action, new)


ADAPTER = PgxEnv
