"""Reference points for TicTacToe against the expert: ``python experiments/ttt_baselines.py``.

Plays ``--games`` games (default 4000) in which a fixed policy moves first against
``opponents.expert``, as MuZero does in the evaluation, and prints win / loss / draw rates for a
uniformly random player, the expert itself and perfect play (minimax). A trained agent's loss
rate means little without them: a random first player already loses ~70% of its games.
"""

from __future__ import annotations

import argparse


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=4000)
    return parser


if __name__ == "__main__":  # a bad argument is answered before JAX loads
    _parser().parse_args()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from offzero import envs  # noqa: E402
from offzero.envs import opponents  # noqa: E402

ENV = envs.make("tictactoe")


def play(first, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One game, ``first`` (player 0) against the expert. Returns (first won, first lost)."""
    k_reset, key = jax.random.split(key)
    state = ENV.reset(k_reset)
    won = lost = jnp.zeros((), bool)
    for _ in range(ENV.max_episode_steps):
        key, k_first, k_expert = jax.random.split(key, 3)
        first_moves = state.current_player == 0
        action = jnp.where(first_moves, first(state, k_first), opponents.expert(state, k_expert))
        state = ENV.step(state, action)
        won = won | (first_moves & (state.reward > 0))
        lost = lost | (~first_moves & (state.reward > 0))
    return won, lost


def main() -> None:
    args = _parser().parse_args()
    keys = jax.random.split(jax.random.PRNGKey(0), args.games)
    for name in ("random", "expert", "minimax"):
        policy = opponents.get_opponent(name)
        won, lost = jax.jit(jax.vmap(lambda k, p=policy: play(p, k)))(keys)
        win, loss = float(won.mean()), float(lost.mean())
        print(f"{name:>8} first vs expert: win {win:.3f}  loss {loss:.3f}  draw {1 - win - loss:.3f}")


if __name__ == "__main__":
    main()
