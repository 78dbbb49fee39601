"""``make(name, **kwargs)``: builds an offzero environment by name."""

from __future__ import annotations

from typing import Any

from offzero.envs.cartpole import Cartpole
from offzero.envs.core import Env
from offzero.envs.minigrid import MiniGrid
from offzero.envs.tictactoe import TicTacToe

ENVS: dict[str, type] = {"cartpole": Cartpole, "minigrid": MiniGrid, "tictactoe": TicTacToe}
_KWARGS: dict[str, tuple[str, ...]] = {"cartpole": (), "minigrid": ("n",), "tictactoe": ()}


def make(name: str, **kwargs: Any) -> Env:
    """Builds env ``name`` in {"cartpole", "minigrid", "tictactoe"}, or a library env
    ``"pgx:<id>"``, ``"gymnax:<id>"``, ``"navix:<id>"`` (``offzero.envs.adapters.make``).

    ``minigrid`` takes ``n`` (static int >= 2, default 3); the others take no kwargs (library
    envs: their adapter's). Raises ``ValueError`` for an unknown name, an unknown kwarg or a bad
    ``n``, and, for a library env, a missing library (naming the install command).
    """
    if isinstance(name, str) and ":" in name:
        from offzero.envs.adapters import make as make_library_env

        return make_library_env(name, **kwargs)
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; expected one of {sorted(ENVS)}")
    unknown = sorted(set(kwargs) - set(_KWARGS[name]))
    if unknown:
        allowed = ", ".join(_KWARGS[name]) or "none"
        raise ValueError(f"{name}: unknown kwargs {unknown}; allowed: {allowed}")
    return ENVS[name](**kwargs)
