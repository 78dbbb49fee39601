"""Library environments behind the offzero env contract: ``pgx:<id>``, ``gymnax:<id>``, ``navix:<id>``.

``make("pgx:connect_four")`` (or ``offzero.envs.make``) builds an object that follows
``offzero.envs.core`` and passes ``offzero.envs.check_env``: finished states absorb, the legal-action
mask and the player to move are the contract's, ``reward`` goes to the player who moved, and a
stochastic env keeps its PRNG key in ``State.inner``, so ``step`` is a pure function of
``(state, action)`` and a cloned state replays exactly (the paper replays greedy actions on a copy
of the env state). This module imports neither JAX nor any library: the library is imported when
such an env is made, and :func:`validate` answers a bad id or a missing library in one line.

The libraries are optional extras: ``pip install -e ".[pgx]"`` (``.[gymnax]``, ``.[navix]``;
``.[envs]`` holds all three).
"""

from __future__ import annotations

import importlib
import importlib.util
import re
from typing import Any

LIBRARIES = ("pgx", "gymnax", "navix")
MODULES = {lib: f"offzero.envs.adapters.{lib}" for lib in LIBRARIES}

# pgx games offzero can play (1 or 2 players): (num_players, max_episode_steps). The step limit is
# the game's own bound where it has one (the longest possible game, or pgx's
# MAX_TERMINATION_STEPS, at which pgx *terminates* the game: chess, shogi, animal_shogi,
# gardner_chess, and Go's size * size * 2), so offzero's truncation never cuts a game pgx would
# go on with; 2048 and backgammon have no bound and are truncated at 1000 steps.
PGX_GAMES: dict[str, tuple[int, int]] = {
    "tic_tac_toe": (2, 9), "connect_four": (2, 42), "othello": (2, 128), "hex": (2, 122),
    "kuhn_poker": (2, 3), "leduc_holdem": (2, 8), "go_9x9": (2, 162), "go_19x19": (2, 722),
    "animal_shogi": (2, 256), "gardner_chess": (2, 256), "chess": (2, 512), "shogi": (2, 512),
    "backgammon": (2, 1000), "2048": (1, 1000),
}
# Ids are used in run directory names (``pgx:connect_four`` -> ``pgx-connect_four``).
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def split_id(env: str) -> tuple[str, str] | None:
    """``"pgx:connect_four"`` -> ``("pgx", "connect_four")``; ``None`` for a name without ':'."""
    if not isinstance(env, str) or ":" not in env:
        return None
    lib, _, game = env.partition(":")
    return lib, game


def install_hint(lib: str) -> str:
    return f'pip install -e ".[{lib}]"'


def installed(lib: str) -> bool:
    """Whether ``lib`` can be imported (found on the path; nothing is imported)."""
    try:
        return importlib.util.find_spec(lib) is not None
    except (ImportError, ValueError):
        return False


def validate(env: str) -> tuple[str, str]:
    """``(library, id)`` of a library env name, or ``ValueError`` with a one-line message: an
    unknown library, a library that is not installed (naming the install command), an id that
    is not a valid path part, or a pgx game offzero cannot play. gymnax and navix ids are checked
    by the library itself when the env is made."""
    parts = split_id(env)
    if parts is None or parts[0] not in LIBRARIES:
        raise ValueError(f"env={env!r} is unknown; allowed: cartpole, minigrid, tictactoe, "
                         + ", ".join(f"{lib}:<id>" for lib in LIBRARIES))
    lib, game = parts
    if not _ID.match(game):
        raise ValueError(f"env={env!r}: the id after '{lib}:' must be letters, digits, '_', '-' "
                         "or '.' (e.g. pgx:connect_four, gymnax:CartPole-v1)")
    if not installed(lib):
        raise ValueError(f"env={env} needs the {lib} library, which is not installed; install it "
                         f"with: {install_hint(lib)}")
    if lib == "pgx" and game not in PGX_GAMES:
        raise ValueError(f"env={env}: pgx game {game!r} is not supported; allowed: "
                         + ", ".join(sorted(PGX_GAMES)))
    return lib, game


def num_players(env: str) -> int:
    """Players of a (validated) library env: pgx's from ``PGX_GAMES``, 1 for gymnax and navix."""
    lib, game = validate(env)
    return PGX_GAMES[game][0] if lib == "pgx" else 1


def make(env: str, **kwargs: Any):
    """The adapter of library env ``env`` (``"pgx:connect_four"``, ``"gymnax:CartPole-v1"``,
    ``"navix:Navix-Empty-5x5-v0"``); ``kwargs`` go to the adapter class. ``ValueError`` as
    :func:`validate`, or for an id the library does not have."""
    lib, game = validate(env)
    module = importlib.import_module(MODULES[lib])
    return module.ADAPTER(game, **kwargs)
