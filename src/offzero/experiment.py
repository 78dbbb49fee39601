"""The host loop: compiled chunks for all seeds at once, metrics written between chunks.

Every seed is one entry of a ``vmap`` axis: ``seeds=10`` is one program, not ten. Between two
jitted calls the host evaluates, appends rows to ``metrics.csv`` (whole rows, see
:mod:`offzero.rundir`) and reports progress through a callback; nothing inside a call syncs with
the host.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import ctypes
import dataclasses
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from offzero import tblog, tracecache
from offzero.checkpoint import CheckpointError, Checkpoints
from offzero.config import (
    FALLBACKS,
    Config,
    base_weights,
    config_to_dict,
    resolve,
    updates_per_move,
    user_keys,
)
from offzero.distributed import is_primary, multi_process, put_global, to_host
from offzero.rundir import (
    FINISHED,
    NEW,
    STARTED,
    MetricsFile,
    RunDirError,
    checkpoint_steps,
    read_rows,
    run_state,
    write_atomic,
)
from offzero.solved import WINDOW_EPISODES, steps_until_solved_episodes
from offzero.train import Trainer, TrainState, decay_mask, make_train

SOLVED_THRESHOLDS = (195.0, 475.0)
TWO_PLAYER_SUMMARY = ("win", "draw", "loss_rate", "muzero_reward", "opponent_reward", "win_first",
                      "draw_first", "loss_first", "win_second", "draw_second", "loss_second",
                      "muzero_reward_second", "opponent_reward_second")
# XLA options for the program that builds the initial state. It runs once, so LLVM's default
# (level 3) optimisation is wasted: level 1 compiles it 2-3x faster (the PRNG's unrolled rounds
# dominate) and gives a bit-identical state (tests/test_runner.py checks it).
INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


def seed_keys(cfg: Config) -> jax.Array:
    """``[seeds, 2]`` the PRNG keys of seeds ``cfg.seed .. cfg.seed + seeds - 1``."""
    return jnp.stack([jax.random.PRNGKey(cfg.seed + i) for i in range(cfg.seeds)])


class Instance(NamedTuple):
    """One entry of the vmapped axis: a (variant, seed) pair with its loss weights."""

    variant: str
    seed: int
    weights: tuple[float, float, float, float]
    decay: tuple[float, float, float, float]


def instances(cfg: Config, variants: list[str] | None = None) -> list[Instance]:
    """``cfg.seeds`` seeds of each variant (default: just ``cfg.variant``), seeds paired across
    variants. Explicit alpha..delta in ``cfg`` apply only when ``variants`` is not given."""
    out = []
    for v in variants or [cfg.variant]:
        vc = cfg if not variants else dataclasses.replace(
            cfg, variant=v, alpha=None, beta=None, gamma=None, delta=None)
        mask = tuple(float(x) for x in decay_mask(vc))
        out += [Instance(v, cfg.seed + i, base_weights(vc), mask) for i in range(cfg.seeds)]
    return out


def entry_arrays(runs: list[Instance]) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The arguments of ``vmap(trainer.init)`` for ``runs``: PRNG keys ``[R, 2]``, loss weights
    ``[R, 4]`` and decay masks ``[R, 4]``."""
    keys = jnp.stack([jax.random.PRNGKey(r.seed) for r in runs])
    weights = jnp.asarray([r.weights for r in runs], jnp.float32)
    decay = jnp.asarray([r.decay for r in runs], jnp.float32)
    return keys, weights, decay


def saved_config(out_dir: Path) -> dict:
    """A run's ``config.json``, with keys added since then set as those older runs ran."""
    saved = json.loads((out_dir / "config.json").read_text())
    saved.setdefault("cpu_devices", 1)  # runs from before the key existed used XLA's one device
    # Every other key added since defaults to the behaviour those runs had (network=fc,
    # search=muzero, ...): keys whose preset came later (FALLBACKS) to what they were before it;
    # the other keys whose default is the game's preset were all there from the start.
    for name, value in FALLBACKS.items():
        saved.setdefault(name, value)
    defaults = Config()
    for f in dataclasses.fields(Config):
        value = getattr(defaults, f.name)
        if not f.name.startswith("_") and value is not None:
            saved.setdefault(f.name, value)
    return saved


def saved_run_config(out_dir: Path, **overrides) -> Config:
    """The resolved config a run directory was made with (:func:`saved_config`), ``overrides``
    applied; raises ``ConfigError`` (or ``OSError`` etc.) as :func:`offzero.config.resolve`."""
    keys = set(user_keys())
    values = {k: v for k, v in saved_config(out_dir).items() if k in keys}
    return resolve(Config(**{**values, **overrides}))


def run_variants(out_dir: Path) -> list[str]:
    """The variants of a run's vmapped axis, in the order the runner built it (a ``run.py``
    run has one; a sweep cell lists them in ``summary.json``)."""
    summary = out_dir / "summary.json"
    if summary.exists():
        return list(json.loads(summary.read_text())["variants"])
    with open(out_dir / "metrics.csv", newline="") as fh:
        return list(dict.fromkeys(row["variant"] for row in csv.DictReader(fh)))


@contextlib.contextmanager
def deferred_interrupt():
    """Ctrl-C as a flag that the host loop checks after each call, instead of an exception.

    Python raises ``KeyboardInterrupt`` in whatever Python code runs when the signal arrives, and
    drops it when that is a garbage-collector callback (JAX installs one): a Ctrl-C early in a run
    was lost that way and the run went on to the end. With this handler the first Ctrl-C stops
    the run after the current call (checkpoint, exit 130); a second one interrupts at once.
    Outside the main thread (no signal handlers there) it only yields an unset event.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


class StoppedUnsaved(KeyboardInterrupt):
    """A second Ctrl-C during a call: the run stopped at once and saved nothing new."""


class RunError(RuntimeError):
    """A run cannot go on (non-finite numbers, a bad checkpoint, a config mismatch)."""


def run_experiment(
    cfg: Config,
    out_dir: Path,
    progress: Callable[[dict], None] | None = None,
    resume: bool = False,
    variants: list[str] | None = None,
) -> dict:
    """Trains ``cfg.seeds`` seeds in one vmapped program, writing into ``out_dir``.

    Writes ``config.json`` first, appends to ``metrics.csv`` at every evaluation point, saves a
    checkpoint every ``checkpoint_every`` train steps, on Ctrl-C and at the end, and writes
    ``summary.json`` at the end. ``resume=True`` continues from the newest checkpoint of
    ``out_dir`` and reproduces the numbers of an uninterrupted run. ``variants`` puts several
    variants on the same vmapped axis as the seeds (one compiled program; ``cfg.offpolicy``
    should then be true if any of them uses the simulated targets). Returns the summary.
    Every file is written whole or not at all (:mod:`offzero.rundir`); a write that fails stops
    the run with a ``WriteError`` and leaves the files written before as they were.
    """
    start = time.perf_counter()
    if cfg.tensorboard:
        tblog.check_installed()  # before anything is written
    trainer = make_train(cfg)
    runs = instances(cfg, variants)
    sharding = run_sharding(cfg, len(runs))
    checkpoints = Checkpoints(out_dir)
    try:
        call, rows = _starting_point(cfg, out_dir, checkpoints, len(runs), resume)
        restore = (lambda like: _restore(checkpoints, like, sharding)) if resume else None
        keys, state, run, compile_evaluation = _start_up(
            trainer, entry_arrays(runs), sharding, restore, trace_cache=True)
        loop = _Loop(cfg, trainer, runs, keys, sharding, run, checkpoints, progress, start,
                     time.perf_counter() - start, compile_evaluation)
        # Only process 0 writes files; the others run the same calls (see offzero.distributed).
        metrics = _open_logs(cfg, out_dir, rows) if is_primary() else None
        # Each call is given its input state (donated), so the host loop must hold the only
        # reference to it: one copy of the state lives at a time, not two or three.
        holder, state = [state], None
        try:
            call, state = _host_loop(loop, holder, call, rows, metrics)
        finally:
            if metrics is not None:
                metrics.close()
        checkpoints.save(call, state)
    except BaseException:
        with contextlib.suppress(Exception):  # after a failed save, closing may fail too
            checkpoints.close()
        raise
    checkpoints.close()
    summary = summarise(cfg, rows)
    summary["wall_s"] = time.perf_counter() - start
    summary["compile_s"] = loop.compile_s
    if is_primary():
        write_atomic(out_dir / "summary.json", json.dumps(summary, indent=2))
    return summary


def _open_logs(cfg: Config, out_dir: Path, rows: list[dict]):
    """``metrics.csv`` starting from ``rows``, and with ``cfg.tensorboard`` the event files too
    (:mod:`offzero.tblog`: the points of ``rows`` they lack are written now)."""
    metrics = MetricsFile(out_dir / "metrics.csv", rows)
    if not cfg.tensorboard:
        return metrics
    try:
        return tblog.Logs(metrics, tblog.EventLog(out_dir / tblog.DIRNAME, rows))
    except BaseException:
        metrics.close()
        raise


def _start_up(trainer: Trainer, arrays: tuple, sharding, restore: Callable | None = None,
              trace_cache: bool = False) -> tuple[jax.Array, TrainState, Callable, Callable]:
    """The entries' PRNG keys (placed as the state is), the first state, the compiled training
    call and ``compile_evaluation`` (:func:`_lower_evaluation`), from :func:`entry_arrays`'
    ``arrays``.

    The training loop only needs the state's shapes, so it is traced from them while a second
    thread (XLA releases the GIL) compiles the initial state's program, and compiled on that
    thread while this one restores a checkpoint (a resume: the initial state is then never
    computed) and traces the evaluation programs, which the host loop compiles while the first
    call trains. A fresh run computes its initial state after the loop is compiled and XLA's heap
    returned (:func:`release_memory`), so the two never share the peak. The initial state is
    computed once, so its program skips LLVM's costly optimisations. The call takes its input
    state as a donation (its buffers become the output's), so a run holds one copy of its
    state, not two. ``trace_cache`` (a trainer made from its config alone): an unsharded call
    is traced once and kept (:mod:`offzero.tracecache`), so a repeated command skips tracing.
    (Compiling the evaluation programs here too, beside the loop's, saved nothing: XLA's
    compiler already uses both cores.)
    """
    if sharding is None:
        init = jax.jit(jax.vmap(trainer.init))
    else:  # every process builds only its own entries
        arrays = put_global(arrays, sharding)
        init = jax.jit(jax.vmap(trainer.init), out_shardings=sharding)
    abstract = jax.eval_shape(init, *arrays)
    if sharding is not None:
        abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding),
                                abstract)
    cached = trace_cache and sharding is None and tracecache.usable()
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="compile") as pool:
        if restore is None:  # its compilation overlaps the loop's tracing
            making_state = pool.submit(init.lower(*arrays).compile, INIT_COMPILER_OPTIONS)
        if cached:
            lowered_run, adapt = tracecache.lowered_call(
                per_entry(trainer.run, None), (abstract,),
                tracecache.key(config_to_dict(trainer.config), abstract), returns_state=True)
        else:
            lowered_run = per_entry(trainer.run, sharding, donate_argnums=0).lower(abstract)
            adapt = lambda compiled: compiled  # noqa: E731
        if restore is None:
            make_state = making_state.result()
        compiling = pool.submit(lowered_run.compile)
        if restore is not None:
            state = restore(abstract)
        compile_evaluation = _lower_evaluation(trainer, abstract, arrays[0], sharding, cached)
        run = adapt(compiling.result())
    release_memory()
    if restore is None:  # built once the compiler's heap is returned: a lower peak
        state = make_state(*arrays)
    return arrays[0], state, run, compile_evaluation


def _starting_point(cfg: Config, out_dir: Path, checkpoints: Checkpoints, entries: int,
                    resume: bool) -> tuple[int, list[dict]]:
    """``(call, rows)`` the host loop starts from, checked before anything is compiled: the
    newest finished checkpoint and the metrics rows before it, or call 0 (then ``config.json``
    is written). A checkpoint whose save did not finish is removed and named in one line."""
    unfinished = checkpoints.discard_unfinished()
    if not resume:
        if checkpoints.latest() is not None:
            raise RunError(f"{checkpoints.directory} holds checkpoints; resume the run or use "
                           "another run directory")
        if is_primary():
            write_atomic(out_dir / "config.json", json.dumps(config_to_dict(cfg), indent=2))
        _note_unfinished(checkpoints, unfinished, "the run starts from the beginning")
        return 0, []
    _check_same_config(cfg, out_dir)
    call = checkpoints.latest()
    if call is None:
        raise CheckpointError(f"no checkpoint in {checkpoints.directory}")
    _note_unfinished(checkpoints, unfinished, f"resuming from checkpoint {call}")
    path = out_dir / "metrics.csv"
    rows = [r for r in _read_rows(path) if int(r["eval_index"]) < call]
    if len(rows) != call * entries:
        raise RunError(f"{path} holds {len(rows)} rows before checkpoint {call}, not the "
                       f"{call * entries} the run wrote; it was changed since (files left as "
                       "they were)")
    return call, rows


def _restore(checkpoints: Checkpoints, like: TrainState, sharding) -> TrainState:
    """The state of the newest checkpoint (the run's lock keeps it the one that
    :func:`_starting_point` chose), placed as the run's state is."""
    _, state = checkpoints.restore(like)
    return state if sharding is None else put_global(state, sharding)


def _note_unfinished(checkpoints: Checkpoints, steps: list[int], then: str) -> None:
    if steps and is_primary():
        names = ", ".join(str(s) for s in steps)
        print(f"note: checkpoint {names} in {checkpoints.directory} was not finished (the run "
              f"stopped while writing it) and was removed; {then}", file=sys.stderr, flush=True)


class _Loop(NamedTuple):
    """What the host loop needs besides the state, call number and rows that it advances."""

    cfg: Config
    trainer: Trainer
    runs: list[Instance]
    keys: jax.Array
    sharding: jax.sharding.NamedSharding | None
    run: Callable  # the compiled training call
    checkpoints: Checkpoints
    progress: Callable[[dict], None] | None
    start: float  # perf_counter at the start of run_experiment
    compile_s: float
    compile_evaluation: Callable  # -> the programs after each call (_lower_evaluation)


def _host_loop(loop: _Loop, holder: list[TrainState], call: int, rows: list[dict],
               metrics: MetricsFile | None) -> tuple[int, TrainState]:
    """Runs calls until ``cfg.steps``: each call's rows go to ``rows`` and ``metrics``, a
    checkpoint every ``checkpoint_every`` train steps and on Ctrl-C. Returns the last call and
    state. The evaluation programs are compiled while the first call trains (dispatch is
    asynchronous), so training starts as soon as its own program exists.

    ``holder`` is a list with the first state, which this takes out, so that no caller keeps
    a reference to a state that a call is given (donated). A Ctrl-C stops after the running
    call and saves its state; a second one during the call stops at once, and since the
    call's input is donated, nothing newer than the last checkpoint is saved then."""
    cfg, checkpoints = loop.cfg, loop.checkpoints
    state = holder.pop()
    steps_per_call = loop.trainer.moves_per_call * updates_per_move(cfg)
    save_every = max(1, round(cfg.checkpoint_every / steps_per_call))
    finite = None
    with deferred_interrupt() as stop:
        if loop.progress is not None and is_primary():  # training starts with the next call
            loop.progress(dict(compiled=True, compile_s=loop.compile_s))
        try:
            while int(jnp.min(state.train_step)) < cfg.steps:
                # Returns at once, the call runs meanwhile; ``state`` is donated to it.
                new_state, call_metrics = loop.run(state)
                state = None
                if finite is None:  # compiled while the first call trains
                    eval_keys_of, evaluate, finite = loop.compile_evaluation()
                # eval_lanes: the call's metrics hold the test games' results already
                results = ({} if evaluate is None
                           else evaluate(new_state, eval_keys_of(loop.keys, call)))
                host = to_host(dict(call_metrics, **results, _ok=finite(new_state.params),
                                    _train_step=new_state.train_step,
                                    _env_steps=new_state.env_steps))
                _check_finite(loop.runs, host, checkpoints)
                new_rows = _rows(loop.runs, host, call, time.perf_counter() - loop.start)
                if metrics is not None:
                    metrics.append(new_rows)
                rows.extend(new_rows)
                state, call = new_state, call + 1
                if call % save_every == 0:
                    checkpoints.save(call, state)
                _report(loop, host, new_rows)
                if stop.is_set():  # Ctrl-C during the call: stop here, state consistent
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            if state is None:  # a second Ctrl-C during a call, whose input was donated
                if is_primary():
                    last = checkpoints.latest()
                    print(f"note: stopped during call {call + 1}; its input state was donated "
                          "to it, so nothing was saved now; the newest checkpoint is "
                          f"{'none' if last is None else checkpoints.directory / str(last)}",
                          file=sys.stderr, flush=True)
                raise StoppedUnsaved from None
            checkpoints.save(call, state)
            raise
    return call, state


def _report(loop: _Loop, host: dict, new_rows: list[dict]) -> None:
    if loop.progress is not None and is_primary():
        loop.progress(dict(
            train_step=int(np.min(host["_train_step"])),
            env_steps=int(np.sum(host["_env_steps"])),
            eval_return=_finite_mean([r["eval_return"] for r in new_rows]),
            wall_s=time.perf_counter() - loop.start, compile_s=loop.compile_s,
        ))


def _finite_mean(values: list[float]) -> float:
    """The mean of the finite values (NaN if none): an ``eval_lanes`` row is NaN until one of
    its lanes has finished a test game."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def per_entry(fn: Callable, sharding: jax.sharding.NamedSharding | None, **jit_kwargs) -> Callable:
    """``jit(vmap(fn))`` over the leading (seed x variant) axis of every argument and result.

    With a sharding, each device runs ``vmap(fn)`` over its own block of entries through
    ``shard_map``, so the program has no communication at all. Plain ``jit`` of sharded inputs
    would leave the partitioning to XLA, which turns the "is any entry still running" test of
    every vmapped ``while_loop`` (mctx's tree walks, the test games) into an all-reduce across
    devices at every iteration: the devices then run in lock-step (docs/performance.md, "One
    single-threaded device per core": 2 processes took 3.5x the time of 1 process that way).
    """
    batched = jax.vmap(fn)
    if sharding is not None:
        # check_vma=False: mctx's loops start from unsharded constants, which the varying-axis
        # checker rejects; nothing here communicates, so there is nothing for it to check.
        batched = jax.shard_map(batched, mesh=sharding.mesh, in_specs=sharding.spec,
                                out_specs=sharding.spec, check_vma=False)
    return jax.jit(batched, **jit_kwargs)


class Restored(NamedTuple):
    """A run restored from its newest checkpoint (see :func:`restore_newest`)."""

    trainer: Trainer
    runs: list[Instance]  # the entries of the (seed x variant) axis, in the runner's order
    keys: jax.Array  # [entries, 2] their PRNG keys
    call: int  # the checkpoint's call number
    state: TrainState  # entries on the leading axis (sharded where the run was)
    sharding: jax.sharding.NamedSharding | None


def restore_newest(cfg: Config, run_dir: Path, variants: list[str]) -> Restored:
    """Rebuilds a ``run.py`` run or a sweep cell of ``variants`` as the runner built it and
    restores its newest checkpoint (``CheckpointError`` if it is corrupt or does not match).

    Call ``distributed.configure_cpu_devices`` with the run's ``cpu_devices`` before JAX starts,
    as the runner does: the checkpoint's arrays are laid out over those devices.
    """
    trainer = make_train(cfg)
    runs = instances(cfg, None if variants == [cfg.variant] else variants)
    keys, weights, decay = entry_arrays(runs)
    like = jax.eval_shape(jax.vmap(trainer.init), keys, weights, decay)
    checkpoints = Checkpoints(run_dir)
    try:
        call, state = checkpoints.restore(like)
    finally:
        checkpoints.close()
    sharding = run_sharding(cfg, len(runs))
    if sharding is not None:
        state = put_global(state, sharding)
    return Restored(trainer, runs, keys, call, state, sharding)


def evaluation_keys(keys: jax.Array, call: jax.Array | int) -> jax.Array:
    """``[entries, 2]`` the keys of the test games played after call ``call`` (0-based) of a run
    whose entries have the PRNG keys ``keys``; the state saved by checkpoint ``c`` was evaluated
    with ``evaluation_keys(keys, c - 1)``."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 10_000 + call))(keys)


def _lower_evaluation(trainer, state, keys, sharding=None, trace_cache=False) -> Callable:
    """The programs each call runs after training, for a state like ``state`` (abstract or
    not), lowered: evaluation keys, test games (none with ``eval_lanes``), finite check.
    Returns ``compile() -> (eval_keys_of, evaluate, finite)``. ``trace_cache`` (an unsharded
    run where :func:`offzero.tracecache.usable`): the test games' traced program is kept too."""
    keys_lowered = jax.jit(evaluation_keys).lower(keys, 0)
    eval_keys = keys_lowered.out_info
    if sharding is not None:
        eval_keys = jax.ShapeDtypeStruct(eval_keys.shape, eval_keys.dtype, sharding=sharding)
    adapt = lambda compiled: compiled  # noqa: E731
    if trainer.lanes:
        lowered = None
    elif trace_cache:
        args = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (state, eval_keys))
        lowered, adapt = tracecache.lowered_call(
            per_entry(trainer.evaluate, None), args,
            tracecache.key(config_to_dict(trainer.config), args, program="evaluate"))
    else:
        lowered = per_entry(trainer.evaluate, sharding).lower(state, eval_keys)
    finite_lowered = jax.jit(jax.vmap(_all_finite)).lower(state.params)

    def compile_all():
        evaluate = None if lowered is None else adapt(lowered.compile())
        programs = keys_lowered.compile(), evaluate, finite_lowered.compile()
        release_memory()
        return programs

    return compile_all


def release_memory() -> None:
    """Returns freed heap to the OS (glibc ``malloc_trim``; a no-op elsewhere).

    XLA's compiler frees several hundred MB after compiling the loop, but glibc keeps it mapped;
    trimming once after compilation lowers the run's resident memory (docs/performance.md,
    "Start-up and memory").
    """
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def run_sharding(cfg: Config, size: int) -> jax.sharding.NamedSharding | None:
    """How the leading (seed x variant) axis of ``size`` entries is split over devices.

    A 1-D mesh over the first ``cfg.devices`` devices (0 = all; in several processes, always all
    devices of all processes). Everything downstream is vmapped over that axis with no
    cross-entry communication, and ``per_entry`` runs each device's block on its own. ``None`` (arrays stay
    where they are) for one device or, in one process, an axis that does not divide evenly.
    """
    devices = jax.devices()[: cfg.devices or None]
    if multi_process():
        if cfg.devices not in (0, len(jax.devices())):
            raise RunError(f"devices={cfg.devices}: a run over {jax.process_count()} processes "
                           f"uses all {len(jax.devices())} devices; give devices=0")
        devices = jax.devices()
        if size % len(devices):
            raise RunError(f"{size} seeds x variants do not split evenly over the "
                           f"{len(devices)} devices of {jax.process_count()} processes")
    if len(devices) < 2 or size % len(devices):
        return None
    mesh = jax.sharding.Mesh(np.asarray(devices), ("runs",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("runs"))


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def _check_finite(runs: list[Instance], host: dict, checkpoints) -> None:
    """``host``: the gathered metrics with ``_ok`` (parameters finite) and ``_train_step``."""
    loss_ok = np.isfinite(np.asarray(host["loss"]))
    ok = loss_ok & np.asarray(host["_ok"])
    if not ok.all():
        i = int(np.argmin(ok))
        what = "the loss" if not loss_ok[i] else "the parameters"
        if not loss_ok[i]:  # name the terms that went bad (the call's means of each metric)
            bad = [k for k, v in host.items() if not k.startswith("_") and np.ndim(v) == 1
                   and not np.isfinite(v[i])]
            what += f" ({', '.join(sorted(bad))})"
        last = checkpoints.latest()
        raise RunError(
            f"NaN or inf in {what} of seed {runs[i].seed} (variant {runs[i].variant}) by train step "
            f"{int(host['_train_step'][i])}; stopped, the last good checkpoint is "
            f"{'none' if last is None else checkpoints.directory / str(last)}")


def _check_same_config(cfg: Config, out_dir: Path) -> None:
    path = out_dir / "config.json"
    if not path.exists():
        raise RunError(f"resume=true but {path} does not exist")
    diff = _config_difference(cfg, out_dir)
    if diff is not None:
        k, now, saved = diff
        raise RunError(f"resume=true but {k}={now!r} differs from the run's "
                       f"{k}={saved!r} ({path})")


# Keys a resumed run may give another value: they change when the run saves, not what it
# computes (config.json keeps the value the run started with).
RESUME_FREE_KEYS = {"checkpoint_every"}


def _config_difference(cfg: Config, out_dir: Path) -> tuple[str, object, object] | None:
    """The first key (with today's and the run's value) where ``cfg`` differs from the config
    ``out_dir`` was made with, or None; ``RESUME_FREE_KEYS`` are not compared."""
    saved = saved_config(out_dir)
    now = config_to_dict(cfg)
    diff = [k for k in sorted(set(saved) | set(now))
            if k not in RESUME_FREE_KEYS and saved.get(k) != now.get(k)]
    return (diff[0], now.get(diff[0]), saved.get(diff[0])) if diff else None


def plan_run(cfg: Config, out_dir: Path, resume: bool) -> str:
    """What running ``cfg`` in ``out_dir`` does, from the directory's state
    (:func:`offzero.rundir.run_state`): ``"start"`` (nothing of a run there, or a run of this
    config stopped before its first checkpoint: started from the beginning), ``"resume"``
    (``resume=True`` and a checkpoint) or ``"finished"`` (``resume=True`` and a finished run of
    this config). Raises ``RunDirError`` (one line; nothing is written) in every other case."""
    state = run_state(out_dir)
    if state is None:
        raise RunDirError(f"out={out_dir} already exists and holds no run (no config.json); "
                          "choose another out= (nothing was written)")
    if state == NEW:
        return "start"
    try:
        diff = _config_difference(cfg, out_dir)
    except (OSError, ValueError) as err:
        raise RunDirError(f"out={out_dir}: its config.json cannot be read ({err}); choose "
                          "another out= (nothing was written)") from None
    if diff is not None:
        k, now, saved = diff
        raise RunDirError(f"out={out_dir} holds a run with {k}={saved!r}, not {k}={now!r}; give "
                          "the run's value or choose another out= (nothing was written)")
    if state == STARTED:
        return "start"
    if not resume:
        if state == FINISHED:
            what, hint = "a finished run", "choose another out="
        else:
            what = f"a run stopped at checkpoint {checkpoint_steps(out_dir)[-1]}"
            hint = "add resume=true to continue it, or choose another out="
        raise RunDirError(f"out={out_dir} already exists, with {what}; {hint} "
                          "(nothing was written)")
    return "finished" if state == FINISHED else "resume"


def _read_rows(path: Path) -> list[dict]:
    ints = ("seed", "train_step", "env_steps", "eval_index")
    conv = lambda k, v: v if k == "variant" else int(v) if k in ints else float(v)
    return [{k: conv(k, v) for k, v in r.items()} for r in read_rows(path)]


def _rows(runs: list[Instance], host: dict, call: int, wall: float) -> list[dict]:
    """One CSV row per entry from the gathered metrics (keys starting with ``_`` are not rows)."""
    rows = []
    for i, r in enumerate(runs):
        row = dict(variant=r.variant, seed=r.seed, eval_index=call,
                   train_step=int(host["_train_step"][i]), env_steps=int(host["_env_steps"][i]),
                   wall_s=round(wall, 3))
        row.update({k: float(np.asarray(v)[i]) for k, v in sorted(host.items())
                    if not k.startswith("_")})
        rows.append(row)
    return rows


def summarise(cfg: Config, rows: list[dict]) -> dict:
    """Per variant: final and best returns per seed and across seeds, Cartpole steps until
    solved, two-player W/D/L (per side too with ``eval_second``). A single-variant run also has
    these at the top level."""
    names = list(dict.fromkeys(r.get("variant", cfg.variant) for r in rows))
    per = {v: _summarise_variant(cfg, [r for r in rows if r.get("variant", cfg.variant) == v])
           for v in names}
    out = dict(env=cfg.env, n=cfg.n, variants=per)
    if len(per) == 1:
        out.update(dict(variant=names[0], **per[names[0]]))
    return out


def _summarise_variant(cfg: Config, rows: list[dict]) -> dict:
    seeds = sorted({r["seed"] for r in rows})
    by_seed = {s: [r for r in rows if r["seed"] == s] for s in seeds}
    final = [by_seed[s][-1]["eval_return"] for s in seeds]
    best = [max((r["eval_return"] for r in by_seed[s] if math.isfinite(r["eval_return"])),
                default=math.nan) for s in seeds]
    out = dict(
        seeds=seeds,
        final_return=dict(per_seed=final, mean=float(np.mean(final)), std=float(np.std(final))),
        best_return=dict(per_seed=best, mean=float(np.mean(best))),
        train_steps=[by_seed[s][-1]["train_step"] for s in seeds],
    )
    if cfg.env == "cartpole" or cfg.env == "gymnax:CartPole-v1":
        out["steps_until_solved"] = {
            str(int(t)): steps_until_solved(rows, t) for t in SOLVED_THRESHOLDS}
        # gym's definition: the mean of the last 100 test episodes (offzero.solved)
        out[f"steps_until_solved_{WINDOW_EPISODES}_episodes"] = {
            str(int(t)): steps_until_solved_episodes(rows, t, cfg.eval_episodes)
            for t in SOLVED_THRESHOLDS}
    for key in TWO_PLAYER_SUMMARY:  # two-player games (and the per-side ones of eval_second)
        if rows and key in rows[-1]:
            vals = [by_seed[s][-1][key] for s in seeds]
            out[key] = dict(per_seed=vals, mean=float(np.mean(vals)), std=float(np.std(vals)))
    return out


def steps_until_solved(rows: list[dict], threshold: float) -> dict:
    """Per seed: the first evaluation's train step whose mean test return >= ``threshold``.
    Across seeds: the first evaluation index at which the mean over seeds >= ``threshold``
    (reported as the mean train step of that evaluation). ``None`` where never reached."""
    seeds = sorted({r["seed"] for r in rows})
    per_seed = {}
    for s in seeds:
        hits = [r["train_step"] for r in rows if r["seed"] == s and r["eval_return"] >= threshold]
        per_seed[str(s)] = hits[0] if hits else None
    evals = [[r for r in rows if r["seed"] == s] for s in seeds]
    across = None
    for i in range(min(len(e) for e in evals)):
        if np.mean([e[i]["eval_return"] for e in evals]) >= threshold:
            across = int(np.mean([e[i]["train_step"] for e in evals]))
            break
    return dict(per_seed=per_seed, across_seeds=across)


def eta_seconds(done: int, total: int, elapsed: float) -> float:
    return math.inf if done <= 0 else elapsed * (total - done) / done
