"""JAX-native environments for offzero (importable as ``offzero.envs``).

``make(name, **kwargs)`` builds "cartpole", "minigrid" (``n``) or "tictactoe"; every env follows
the contract of ``core`` (``reset(key) -> State``, ``step(state, action) -> State``) and passes
``check_env``. Importing this package also registers the gymnasium ids ``offzero/CartPole-v1``,
``offzero/MiniGrid-v0`` and ``offzero/TicTacToe-v0`` (see ``gym``).
"""
from offzero.envs.cartpole import Cartpole
from offzero.envs.check import check_env
from offzero.envs.core import AutoReset, Env, State
from offzero.envs.gym import register_envs
from offzero.envs.minigrid import MiniGrid
from offzero.envs.opponents import OPPONENTS, expert, get_opponent, minimax, random
from offzero.envs.registry import ENVS, make
from offzero.envs.tictactoe import TicTacToe

register_envs()

__all__ = [
    "ENVS",
    "OPPONENTS",
    "AutoReset",
    "Cartpole",
    "Env",
    "MiniGrid",
    "State",
    "TicTacToe",
    "check_env",
    "expert",
    "get_opponent",
    "make",
    "minimax",
    "random",
    "register_envs",
]
