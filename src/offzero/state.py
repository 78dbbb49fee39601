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

    def params_for_acting(self) -> Any:
        """The parameters self-play searches and builds the simulated targets with."""
        return self.params


@struct.dataclass
class ActorTrainState(TrainState):
    """The state of a run with ``actor_lag > 0``: self-play acts with ``acting_params``, a copy of
    ``params`` refreshed every ``actor_lag`` updates (:func:`offzero.train.make_actor_refresh`).

    A subclass rather than a field set to ``None`` at ``actor_lag=0``, so the state, and every
    checkpoint, of a run without the key has exactly the layout it had before the key existed
    (orbax refuses a target tree with a ``None`` field that the checkpoint lacks).
    """

    acting_params: Any

    def params_for_acting(self) -> Any:
        return self.acting_params


@struct.dataclass
class LanesTrainState(TrainState):
    """The state of a run with ``eval_lanes``: ``test`` holds the test games that play beside
    self-play (:class:`offzero.testgames.TestLanes`). A subclass for the reason
    :class:`ActorTrainState` is one."""

    test: Any


@struct.dataclass
class ActorLanesTrainState(ActorTrainState):
    """``actor_lag > 0`` and ``eval_lanes``: both extra fields."""

    test: Any


def state_class(actor_lag: bool, lanes: bool) -> type[TrainState]:
    """The TrainState (sub)class with the fields these keys need and no others."""
    return {(False, False): TrainState, (True, False): ActorTrainState,
            (False, True): LanesTrainState, (True, True): ActorLanesTrainState}[actor_lag, lanes]
