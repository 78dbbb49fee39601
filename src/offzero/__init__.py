"""offzero: MuZero with off-policy targets taken from the mctx search tree (JAX).

The curated public API; everything else is an implementation detail.
"""

from offzero.config import Config, ConfigError, resolve
from offzero.greedy_path import (
    ExtendInfo,
    GreedyPath,
    extend_greedy_path,
    greedy_path,
    greedy_value_targets,
)
from offzero.offpolicy import OffPolicyTargets, clone_rollout, offpolicy_targets
from offzero.train import Trainer, TrainState, make_train

__version__ = "0.1.0"

__all__ = [
    "Config",
    "ConfigError",
    "ExtendInfo",
    "GreedyPath",
    "OffPolicyTargets",
    "TrainState",
    "Trainer",
    "clone_rollout",
    "extend_greedy_path",
    "greedy_path",
    "greedy_value_targets",
    "make_train",
    "offpolicy_targets",
    "resolve",
]
