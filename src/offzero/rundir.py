"""A run directory: which state it is in, who is using it, and writes that a kill or a full disk
cannot leave half done.

The runner and the sweep decide from :func:`run_state` what the same command does next:

- ``new``: absent, or holding nothing of a run (a run killed during start-up): started there.
- ``started``: ``config.json`` but no finished checkpoint (killed before the first): started
  again from the beginning, which rewrites the same metrics rows.
- ``checkpointed``: a finished checkpoint and no ``summary.json``: ``resume=true`` continues.
- ``finished``: ``summary.json`` exists: nothing is left to do.
- ``None``: anything else (files that are not a run of ours): never touched.

``config.json``, ``summary.json`` and a rewritten ``metrics.csv`` are written to a temporary file
and renamed over the old one, so a kill leaves either the old or the new file; rows are appended
to ``metrics.csv`` whole or not at all (a failed append is cut back). One process at a time uses
a directory: :class:`RunLock` holds an ``flock`` on ``run.lock``, which the kernel releases when
that process ends, however it ends.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import io
import os
import re
import socket
import sys
import time
from pathlib import Path

LOCK_NAME = "run.lock"
NEW, STARTED, CHECKPOINTED, FINISHED = "new", "started", "checkpointed", "finished"
TMP_SUFFIX = ".tmp"  # `.<name>.tmp` beside <name> while it is being written


class RunDirError(Exception):
    """The run directory cannot be used as asked (a one-line message; the runners exit 2)."""


class WriteError(RuntimeError):
    """A file of the run could not be written (full disk, quota, ...); names the path."""

    def __init__(self, path: Path | str, reason: str):
        self.path = Path(path)
        super().__init__(f"could not write {path}: {reason}")


def reason(err: BaseException) -> str:
    """A one-line reason for ``err``: the ``strerror`` of an ``OSError`` in its chain or of an
    OS error code in its text (tensorstore's "[os_error_code='28']"), else its first line."""
    cause, depth = err, 0
    while cause is not None and depth < 10:
        if isinstance(cause, OSError) and cause.strerror:
            return cause.strerror
        cause, depth = cause.__cause__ or cause.__context__, depth + 1
    code = re.search(r"os_error_code='?(\d+)", str(err))
    if code:
        return os.strerror(int(code.group(1)))
    text = str(err).strip().splitlines()
    return text[0][:300] if text else type(err).__name__


def checkpoint_steps(run_dir: Path) -> list[int]:
    """The finished checkpoints of ``run_dir``, oldest first. Orbax writes a step into
    ``<step>.orbax-checkpoint-tmp`` and renames it to ``<step>`` once complete."""
    directory = Path(run_dir) / "checkpoints"
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit() and p.is_dir())


def _own_names() -> set[str]:
    """Files this module may leave in a directory that holds nothing of a run yet."""
    return {LOCK_NAME, *(f".{n}{TMP_SUFFIX}" for n in ("config.json", "metrics.csv", "summary.json"))}


def run_state(run_dir: Path) -> str | None:
    """``new``, ``started``, ``checkpointed``, ``finished`` or ``None`` (see the module)."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        return NEW
    if not run_dir.is_dir():
        return None
    if (run_dir / "config.json").is_file():
        if (run_dir / "summary.json").is_file():
            return FINISHED
        return CHECKPOINTED if checkpoint_steps(run_dir) else STARTED
    names = {p.name for p in run_dir.iterdir()} - _own_names()
    checkpoints = run_dir / "checkpoints"
    if names <= {"checkpoints"} and not (checkpoints.exists() and any(checkpoints.iterdir())):
        return NEW
    return None


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}{TMP_SUFFIX}")


def _write_all(fd: int, data: bytes) -> None:
    """``os.write`` until every byte is written (a write may take only part of them)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def write_atomic(path: Path, text: str | bytes) -> None:
    """Writes ``text`` (a string, or bytes as they are) to ``path`` through a temporary file
    renamed over it: a kill leaves the old file or the new one, and a failed write
    (``WriteError``) leaves the old one."""
    path = Path(path)
    tmp = _tmp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            _write_all(fd, text.encode() if isinstance(text, str) else text)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise WriteError(path, reason(err)) from None


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file, without a last line that lacks its newline (cut by a kill)."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return list(csv.DictReader(io.StringIO(text, newline="")))


class MetricsFile:
    """``metrics.csv``: starts as ``rows`` (written whole, see :func:`write_atomic`), then
    :meth:`append` adds the rows of each call whole; one that fails is cut back off the file."""

    def __init__(self, path: Path, rows: list[dict]):
        self.path = Path(path)
        self._fields = list(rows[0]) if rows else None
        write_atomic(self.path, self._format(rows, header=True) if rows else "")
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def _format(self, rows: list[dict], header: bool) -> str:
        buffer = io.StringIO(newline="")
        writer = csv.DictWriter(buffer, fieldnames=self._fields or list(rows[0]))
        if header:
            writer.writeheader()
        writer.writerows(rows)
        return buffer.getvalue()

    def append(self, rows: list[dict]) -> None:
        data = self._format(rows, header=self._fields is None).encode()
        size = os.fstat(self._fd).st_size
        try:
            _write_all(self._fd, data)
        except OSError as err:
            try:
                os.ftruncate(self._fd, size)  # drop the part that was written
            except OSError:
                pass  # read_rows drops an unfinished last line
            raise WriteError(self.path, reason(err)) from None
        self._fields = self._fields or list(rows[0])

    def close(self) -> None:
        os.close(self._fd)


def _holder(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    words = os.read(fd, 200).decode(errors="replace").split()
    return f"process {words[0]} on {words[1]}" if len(words) >= 2 else "another process"


def _in_use(run_dir: Path, holder: str) -> RunDirError:
    return RunDirError(f"{run_dir} is in use by {holder} ({run_dir / LOCK_NAME}); wait for it to "
                       "end or stop it (nothing was written)")


def check_not_in_use(run_dir: Path) -> None:
    """Raises ``RunDirError`` if a live process holds ``run_dir``'s lock; writes nothing."""
    path = Path(run_dir) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return  # no lock file (or none readable): nobody is using it through this module
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _in_use(Path(run_dir), _holder(fd)) from None
    except OSError:
        pass  # no locks on this filesystem; RunLock says so
    finally:
        os.close(fd)


def _lock(fd: int, tries: int = 10) -> None:
    """``flock(LOCK_EX | LOCK_NB)``, tried a few times 50 ms apart: :func:`check_not_in_use` of
    another process may hold a shared lock for a moment; a real holder keeps it."""
    for attempt in range(tries):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if attempt == tries - 1:
                raise
            time.sleep(0.05)


class RunLock:
    """The exclusive lock on ``run_dir`` (created if absent) for as long as this process holds
    this object: ``run.lock`` carries the holder's PID and host. A second process is refused
    with ``RunDirError``; the lock of a killed process is free again, as the kernel drops it.
    Leftover ``.<name>.tmp`` files of a killed writer are removed once the lock is held."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.run_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            _lock(self._fd)
        except BlockingIOError:
            holder = _holder(self._fd)
            os.close(self._fd)
            raise _in_use(self.run_dir, holder) from None
        except OSError as err:  # e.g. ENOLCK on a filesystem without locks: run unguarded
            if err.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
            print(f"note: cannot lock {self.run_dir / LOCK_NAME} ({reason(err)}); a second "
                  "process on this directory would not be refused", file=sys.stderr)
        try:
            os.ftruncate(self._fd, 0)
            _write_all(self._fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        except OSError:
            pass  # the flock is the lock; the text only names the holder
        for name in _own_names() - {LOCK_NAME}:
            (self.run_dir / name).unlink(missing_ok=True)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
