"""JAX-native environments for offzero (importable as ``offzero.envs``).

``make(name, **kwargs)`` builds "cartpole", "minigrid" (``n``) or "tictactoe", or a library env
"pgx:<id>", "gymnax:<id>", "navix:<id>" (``offzero.envs.adapters``, the library an optional
extra); every env follows the contract of ``core`` (``reset(key) -> State``,
``step(state, action) -> State``) and passes ``check_env``. ``kply`` is a k-ply search opponent
of any env. The gymnasium ids ``offzero/CartPole-v1``, ``offzero/MiniGrid-v0`` and
``offzero/TicTacToe-v0`` are registered on explicit use: ``import offzero.envs.gym`` (or
``offzero.envs.register_envs()``), or name the module in the id,
``gymnasium.make("offzero.envs.gym:offzero/CartPole-v1")``. Names are imported lazily, so
``import offzero.envs`` alone loads neither gymnasium nor any env.
"""

from __future__ import annotations

from offzero.lazy import lazy_names

_API = {
    "Cartpole": "offzero.envs.cartpole",
    "check_env": "offzero.envs.check",
    "AutoReset": "offzero.envs.core",
    "Env": "offzero.envs.core",
    "State": "offzero.envs.core",
    "register_envs": "offzero.envs.gym",
    "kply": "offzero.envs.kply",
    "MiniGrid": "offzero.envs.minigrid",
    "OPPONENTS": "offzero.envs.opponents",
    "expert": "offzero.envs.opponents",
    "get_opponent": "offzero.envs.opponents",
    "minimax": "offzero.envs.opponents",
    "random": "offzero.envs.opponents",
    "ENVS": "offzero.envs.registry",
    "make": "offzero.envs.registry",
    "TicTacToe": "offzero.envs.tictactoe",
}

__all__ = sorted(_API)
__getattr__, __dir__ = lazy_names("offzero.envs", globals(), _API)
