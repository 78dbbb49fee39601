"""offzero: MuZero with off-policy targets taken from the mctx search tree (JAX).

The curated public API, imported lazily: ``import offzero.greedy_path`` (the mctx extension)
loads only jax, chex and mctx, and ``offzero.make_train`` loads the rest on first use.
"""

from __future__ import annotations

from offzero.lazy import lazy_names

__version__ = "0.1.0"

# public name -> the module that defines it
_API = {
    "Config": "offzero.config",
    "ConfigError": "offzero.config",
    "resolve": "offzero.config",
    "ExtendInfo": "offzero.greedy_path",
    "GreedyPath": "offzero.greedy_path",
    "extend_greedy_path": "offzero.greedy_path",
    "greedy_path": "offzero.greedy_path",
    "greedy_value_targets": "offzero.greedy_path",
    "OffPolicyTargets": "offzero.offpolicy",
    "clone_rollout": "offzero.offpolicy",
    "offpolicy_targets": "offzero.offpolicy",
    "SearchPolicy": "offzero.policies",
    "make_policy": "offzero.policies",
    "TrainState": "offzero.state",
    "Trainer": "offzero.train",
    "make_train": "offzero.train",
}

__all__ = sorted(_API)
__getattr__, __dir__ = lazy_names("offzero", globals(), _API)
