import jax

# Catch silent broadcasting bugs, as mctx's tests do.
jax.config.update("jax_numpy_rank_promotion", "raise")

# Whole-loop programs take tens of seconds to compile on CPU; tests that build the same program
# more than once (resume, determinism) reuse it through JAX's persistent compilation cache.
import tempfile  # noqa: E402

jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="offzero-jax-cache-"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
