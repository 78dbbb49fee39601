import jax

# Catch silent broadcasting bugs, as mctx's tests do.
jax.config.update("jax_numpy_rank_promotion", "raise")

# Whole-loop programs take tens of seconds to compile on CPU; tests that build the same program
# more than once (resume, determinism) reuse it through JAX's persistent compilation cache.
# One cache for the whole test session: every pytest-xdist worker and every script a test starts
# as a subprocess inherit OFFZERO_COMPILE_CACHE from the first process that loads this file, and
# the scripts' compile_cache key reads it (offzero.cli.compile_cache_dir).
import os  # noqa: E402
import tempfile  # noqa: E402

_CACHE = os.environ.setdefault("OFFZERO_COMPILE_CACHE", tempfile.mkdtemp(prefix="offzero-jax-cache-"))
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)


import errno  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture
def fail_write():
    """``fail_write(patcher, suffix, nth)``: through ``patcher`` (pytest's ``monkeypatch`` or one
    of its contexts), the ``nth`` write by ``offzero.rundir`` to a file whose path ends with
    ``suffix`` writes half its bytes and then fails with ENOSPC, as on a disk that fills up."""
    from offzero import rundir

    def install(patcher, suffix: str, nth: int) -> None:
        real = rundir._write_all
        seen = []

        def write_all(fd, data):
            if os.readlink(f"/proc/self/fd/{fd}").endswith(suffix):
                seen.append(fd)
                if len(seen) == nth:
                    real(fd, data[: len(data) // 2])
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            real(fd, data)

        patcher.setattr(rundir, "_write_all", write_all)

    return install
