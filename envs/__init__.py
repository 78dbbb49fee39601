"""JAX-native environments for offzero (importable as ``offzero.envs``)."""
from offzero.envs.core import AutoReset, Env, State

__all__ = ["AutoReset", "Env", "State"]
