"""offzero: MuZero with off-policy targets taken from the mctx search tree (JAX)."""

__version__ = "0.1.0"
