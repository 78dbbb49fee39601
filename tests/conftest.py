import jax

# Catch silent broadcasting bugs, as mctx's tests do.
jax.config.update("jax_numpy_rank_promotion", "raise")

# Whole-loop programs take tens of seconds to compile on CPU, and compiling is most of the
# suite's time. So the suite keeps one persistent compilation cache (what run.py does for users,
# offzero.cli.enable_compile_cache), in its own directory so test programs stay out of the
# users': $OFFZERO_TEST_COMPILE_CACHE, default ~/.cache/offzero/jax-tests. A repeated run loads
# the programs it compiled before; an entry's key is the program and the JAX/XLA versions and
# flags, so changed code compiles afresh (a whole suite's entries take about 25 MB; nothing is
# evicted, so remove the directory to reclaim it). OFFZERO_TEST_COMPILE_CACHE=off gives a cold
# run: a fresh directory, removed at the end. Every pytest-xdist worker and every script a test
# starts as a subprocess inherit the directory through OFFZERO_COMPILE_CACHE from the first
# process that loads this file, and the scripts' compile_cache key reads it
# (offzero.cli.compile_cache_dir).
import atexit  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

if "OFFZERO_COMPILE_CACHE" not in os.environ:  # the first process of the session
    _wanted = os.environ.get("OFFZERO_TEST_COMPILE_CACHE",
                             str(Path("~/.cache/offzero/jax-tests").expanduser()))
    if _wanted == "off":
        _wanted = tempfile.mkdtemp(prefix="offzero-jax-cache-")
        atexit.register(shutil.rmtree, _wanted, ignore_errors=True)
    os.environ["OFFZERO_COMPILE_CACHE"] = _wanted
_CACHE = os.environ["OFFZERO_COMPILE_CACHE"]
Path(_CACHE).mkdir(parents=True, exist_ok=True)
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


@pytest.fixture
def stopped_and_resumed(tmp_path):
    """``stopped_and_resumed(cfg) -> (rows, stopped, resumed, run_dir)``: the ``metrics.csv``
    rows (without ``wall_s``) of an uninterrupted run of ``cfg``, of the same run stopped by a
    Ctrl-C after its first call, and of that run resumed (in ``run_dir``)."""
    import csv

    from offzero.experiment import run_experiment

    def rows(path):
        with open(path, newline="") as fh:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]

    def stop_after_first_call(p):
        if not p.get("compiled"):
            raise KeyboardInterrupt

    def run(cfg):
        full, killed = tmp_path / "full", tmp_path / "killed"
        full.mkdir()
        killed.mkdir()
        run_experiment(cfg, full)
        with pytest.raises(KeyboardInterrupt):
            run_experiment(cfg, killed, progress=stop_after_first_call)
        stopped = rows(killed / "metrics.csv")
        run_experiment(cfg, killed, resume=True)
        return rows(full / "metrics.csv"), stopped, rows(killed / "metrics.csv"), killed

    return run
