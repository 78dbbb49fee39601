"""Save and restore the whole training state of every seed with orbax-checkpoint.

The state is one pytree (parameters, optimiser state, replay buffer with priorities, env states,
RNG keys and counters, with a leading seed axis), so a checkpoint is one ``StandardSave``. Beside
it we keep the host loop's position (the number of completed host calls) so a resumed run repeats
exactly the calls, and therefore the numbers, of an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from offzero.offpolicy import OffPolicyTargets
from offzero.rundir import WriteError, reason, write_atomic

UNFINISHED_MARK = ".orbax-checkpoint-tmp"  # in orbax's name for a step still being written


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupt, or does not match the run's config/state."""


class Checkpoints:
    """Checkpoints of one run directory (``<run>/checkpoints/<call>``), the newest two kept."""

    def __init__(self, run_dir: Path):
        self.directory = (Path(run_dir) / "checkpoints").absolute()
        self._manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False,
                                                 create=True),
        )

    def save(self, call: int, state: Any) -> None:
        """Saves ``state`` as of ``call`` completed host calls (a no-op if already saved)."""
        if self.latest() == call:
            return
        self._save(call, state)
        if jax.process_index() == 0:  # every process writes its shards; one writes this note
            write_atomic(self.directory / "latest.json", json.dumps({"call": call}))

    def _save(self, call: int, state: Any) -> None:
        """Orbax's save; a failure (full disk, ...) is a ``WriteError`` naming the step, and the
        run stops with that one line (:func:`_quiet_writers` stays on). The step's temporary
        directory is left to :meth:`discard_unfinished`; older steps stay as they were."""
        restore = _quiet_writers()
        try:
            self._manager.save(call, args=ocp.args.StandardSave(state), force=True)
            self._manager.wait_until_finished()
        except Exception as err:  # orbax and tensorstore raise many types for a failed write
            raise WriteError(self.directory / str(call), reason(err)) from None
        except BaseException:
            restore()
            raise
        restore()

    def unfinished(self) -> dict[int, Path]:
        """Steps whose save did not finish (the process was killed or its write failed), with
        their temporary directories (``<step>.orbax-checkpoint-tmp[-<time>]``)."""
        if not self.directory.is_dir():
            return {}
        found = {}
        for path in self.directory.iterdir():
            step = path.name.split(".")[0]
            if UNFINISHED_MARK in path.name and step.isdigit():
                found[int(step)] = path
        return dict(sorted(found.items()))

    def discard_unfinished(self) -> list[int]:
        """Removes the temporary directories of :meth:`unfinished` steps (process 0 only; they
        hold no usable checkpoint) and returns those steps."""
        found = self.unfinished()
        if jax.process_index() == 0:
            for path in found.values():
                shutil.rmtree(path, ignore_errors=True)
        return list(found)

    def latest(self) -> int | None:
        return self._manager.latest_step()

    def restore(self, like: Any) -> tuple[int, Any]:
        """Restores the newest checkpoint into the structure/shapes/dtypes of ``like``."""
        call = self.latest()
        if call is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        try:
            state = self._restore(call, abstract)
        except Exception as err:  # orbax raises many types for corrupt/mismatched files
            legacy = _legacy_layout(abstract)
            try:  # checkpoints written before the off-policy targets were one typed pytree
                if legacy is None:
                    raise err
                state = _from_legacy_layout(self._restore(call, legacy))
            except Exception:
                first = str(err).splitlines()[0] if str(err) else type(err).__name__
                raise CheckpointError(
                    f"checkpoint {self.directory / str(call)} is corrupt or does not match this "
                    f"config: {first[:300]}") from None
        mismatched = [
            jax.tree_util.keystr(path) for path, a, b in _leaves_with_path(state, like)
            if a.shape != b.shape or a.dtype != b.dtype
        ]
        if mismatched:
            raise CheckpointError(
                f"checkpoint {call} does not match this config (e.g. {mismatched[0]})")
        return call, state

    def _restore(self, call: int, abstract: Any) -> Any:
        return self._manager.restore(call, args=ocp.args.StandardRestore(abstract))

    def close(self) -> None:
        self._manager.close()


def _quiet_writers() -> Callable[[], None]:
    """Quiets what orbax's writers report beside the error that a failed save raises: the absl
    log of every failed write with its traceback, asyncio's log of the writes left unawaited,
    and the "Event loop is closed" of tensorstore callbacks that finish after the save gave up
    (Python's unraisable hook), some of them after the save has returned. Returns the function
    that restores them."""
    loggers = [logging.getLogger(name) for name in ("absl", "asyncio")]  # orbax logs via absl
    levels = [logger.level for logger in loggers]
    previous = sys.unraisablehook

    def hook(unraisable):
        if not (isinstance(unraisable.exc_value, RuntimeError)
                and "Event loop is closed" in str(unraisable.exc_value)):
            previous(unraisable)

    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    sys.unraisablehook = hook

    def restore() -> None:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)
        sys.unraisablehook = previous

    return restore


_LEGACY_PREFIX = "sim_"  # the replay extras were a dict {"sim_actions": ..., "sim_value": ...}


def _is_targets(x: Any) -> bool:
    return isinstance(x, OffPolicyTargets)


def _legacy_layout(abstract: Any) -> Any | None:
    """``abstract`` with every :class:`OffPolicyTargets` as the older dict of ``sim_*`` fields,
    or None when it holds none (then there is no older layout to try)."""
    found = []

    def to_dict(x):
        if not _is_targets(x):
            return x
        found.append(True)
        return {_LEGACY_PREFIX + k: v for k, v in x._asdict().items()}

    out = jax.tree.map(to_dict, abstract, is_leaf=_is_targets)
    return out if found else None


def _from_legacy_layout(state: Any) -> Any:
    """Inverse of :func:`_legacy_layout` on a restored state."""
    fields = OffPolicyTargets._fields
    keys = {_LEGACY_PREFIX + f for f in fields}

    def is_legacy(x):
        return isinstance(x, dict) and set(x) == keys

    def convert(x):
        return OffPolicyTargets(**{f: x[_LEGACY_PREFIX + f] for f in fields}) if is_legacy(x) else x

    return jax.tree.map(convert, state, is_leaf=is_legacy)


def _leaves_with_path(a: Any, b: Any):
    flat_a = jax.tree_util.tree_flatten_with_path(a)[0]
    flat_b = jax.tree.leaves(b)
    if len(flat_a) != len(flat_b):
        raise CheckpointError("checkpoint has a different structure from this config's state")
    return [(path, x, y) for (path, x), y in zip(flat_a, flat_b, strict=True)]
