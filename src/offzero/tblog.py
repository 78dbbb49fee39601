"""TensorBoard event files of a run (``tensorboard=true``), written host side beside
``metrics.csv`` after each call.

Every column of ``metrics.csv`` but ``variant``, ``seed``, ``eval_index`` and ``train_step`` is a
scalar tag (``eval_return``, ``loss``, ...) at step = the train step, in one directory per
(variant, seed): ``<run>/tensorboard/<variant>/seed_<seed>/``, so ``tensorboard --logdir runs``
shows one curve per seed of every run and sweep cell. tensorboardX writes the files (the
optional extra ``.[tensorboard]``; :func:`check_installed` says so in one line when it is
missing, importing nothing).

``metrics.csv`` is the record and the event files follow it: a run that is resumed (or started
again) adds a new file to each directory, and opening :class:`EventLog` first reads the points
already in that directory's files, then writes only those of the rows that are not there: the
rows kept before the checkpoint that the stopped process had not flushed, then the new ones. So
no (tag, step) is written twice and none of ``metrics.csv`` is missing, whenever the run stopped.
Points past the checkpoint that the stopped process had written keep its values: the resumed run
reproduces every one of them but ``wall_s``, which stays the first process's time.
"""

from __future__ import annotations

import importlib.util
import os
import struct
import time
from pathlib import Path

from offzero.config import ConfigError

DIRNAME = "tensorboard"
NOT_SCALARS = ("variant", "seed", "eval_index", "train_step")
INSTALL_HINT = 'pip install -e ".[tensorboard]"'
_EVENTS = "events.out.tfevents.*"


def check_installed() -> None:
    """:class:`ConfigError` (one line, naming the install command) unless tensorboardX can be
    imported; nothing is imported."""
    try:
        found = importlib.util.find_spec("tensorboardX") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise ConfigError("tensorboard=true needs the tensorboardX library, which is not "
                          f"installed; install it with: {INSTALL_HINT}")


def series_dir(root: Path, row: dict) -> Path:
    """The event directory of ``row``'s (variant, seed)."""
    return Path(root) / str(row["variant"]) / f"seed_{int(row['seed'])}"


def _records(path: Path):
    """The records of a TFRecord file (length, its CRC, data, its CRC), without a last one that
    a kill cut short."""
    data = path.read_bytes()
    pos = 0
    while pos + 12 <= len(data):
        (length,) = struct.unpack_from("<Q", data, pos)
        end = pos + 12 + length + 4
        if end > len(data):
            return
        yield data[pos + 12: pos + 12 + length]
        pos = end


def written_points(directory: Path) -> set[tuple[str, int]]:
    """The (tag, step) of every scalar in the event files of ``directory``."""
    from google.protobuf.message import DecodeError
    from tensorboardX.proto import event_pb2

    seen = set()
    for path in sorted(Path(directory).glob(_EVENTS)):
        for record in _records(path):
            try:
                event = event_pb2.Event.FromString(record)
            except DecodeError:
                break
            seen.update((v.tag, int(event.step)) for v in event.summary.value)
    return seen


class EventLog:
    """The event files under ``root``; ``rows`` (the ``metrics.csv`` rows the run starts from)
    are written at once where they are missing, then :meth:`append` adds each call's rows.

    One event (a record) per row and series, holding that row's scalars, written and flushed
    synchronously by tensorboardX's ``EventsWriter`` (its ``SummaryWriter`` queues events for
    a thread, two threads per directory, and its ``flush`` does not wait for that queue)."""

    def __init__(self, root: Path, rows: list[dict]):
        self.root = Path(root)
        self._seen: dict[Path, set[tuple[str, int]]] = {}
        self._writers: dict = {}
        self.append(rows)

    def _writer(self, directory: Path):
        if directory not in self._writers:
            from tensorboardX.event_file_writer import EventsWriter

            directory.mkdir(parents=True, exist_ok=True)
            # tensorboardX names a file by the second and the host: the suffix keeps the file of
            # a second writer in the same second from replacing the first one's
            n = len(list(directory.glob(_EVENTS)))
            self._writers[directory] = EventsWriter(str(directory / "events"),
                                                    filename_suffix=f".{os.getpid()}.{n}")
        return self._writers[directory]

    def append(self, rows: list[dict]) -> None:
        """Writes the scalars of ``rows`` that the directory does not hold yet, then flushes."""
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.proto.summary_pb2 import Summary

        for row in rows:
            directory = series_dir(self.root, row)
            if directory not in self._seen:
                self._seen[directory] = written_points(directory) if directory.is_dir() else set()
            seen, step = self._seen[directory], int(row["train_step"])
            new = [Summary.Value(tag=k, simple_value=float(v)) for k, v in row.items()
                   if k not in NOT_SCALARS and (k, step) not in seen]
            if new:
                self._writer(directory).write_event(
                    Event(wall_time=time.time(), step=step, summary=Summary(value=new)))
                seen.update((v.tag, step) for v in new)
        for writer in self._writers.values():
            writer.flush()

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()


class Logs:
    """``metrics.csv`` (a :class:`offzero.rundir.MetricsFile`) and an :class:`EventLog`, appended
    together; the CSV first, as it is the record."""

    def __init__(self, metrics, events: EventLog):
        self.metrics, self.events = metrics, events

    def append(self, rows: list[dict]) -> None:
        self.metrics.append(rows)
        self.events.append(rows)

    def close(self) -> None:
        try:
            self.metrics.close()
        finally:
            self.events.close()
