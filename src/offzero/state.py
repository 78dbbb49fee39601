"""The training state of one seed: everything a compiled call reads and returns."""

from __future__ import annotations

from typing import Any

import jax
from flax import struct

from offzero.replay import ReplayBuffer


@struct.dataclass
class TrainState:
    """One seed's whole run state (a pytree; the runner stacks seeds on a leading axis).

    The self-play part (:mod:`offzero.selfplay`) moves ``env_state``, ``slots`` and the buffer's
    games; the learner (:mod:`offzero.learner`) moves ``params``, ``opt_state``, the priorities
    and ``train_step``. ``weights`` and ``decay`` are arrays so that variants can share one
    vmapped program with the seeds.
    """

    params: Any
    opt_state: Any
    buffer: ReplayBuffer
    env_state: Any  # the env's State with leading [E]
    slots: jax.Array  # [E] replay slot of each running game
    key: jax.Array
    train_step: jax.Array  # [] completed updates
    env_steps: jax.Array  # [] environment steps taken
    weights: jax.Array  # [4] starting (alpha, beta, gamma, delta)
    decay: jax.Array  # [4] 1.0 where that weight follows the game's decay schedule, else 0.0
