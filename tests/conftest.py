import jax

# Catch silent broadcasting bugs, as mctx's tests do.
jax.config.update("jax_numpy_rank_promotion", "raise")
