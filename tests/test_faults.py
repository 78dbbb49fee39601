"""Faults a run survives: a kill at any moment (start-up, mid-call, mid-checkpoint), a write that
fails (full disk), a second process on the same run directory, and the same for sweeps.

The default tests inject the faults in-process (a write that raises ENOSPC, an exception where
the process would die); the slow ones SIGKILL real ``run.py`` and ``sweep.py`` processes.
"""

import csv
import errno
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from orbax.checkpoint._src.path import atomicity

from offzero.config import Config, config_to_dict, resolve
from offzero.experiment import RunError, plan_run, run_experiment
from offzero.rundir import (
    FINISHED,
    NEW,
    STARTED,
    RunDirError,
    RunLock,
    WriteError,
    checkpoint_steps,
    run_state,
)

ROOT = Path(__file__).parents[1]
RUN = [sys.executable, str(ROOT / "experiments" / "run.py")]
SWEEP = [sys.executable, str(ROOT / "experiments" / "sweep.py")]
SMALL = dict(env="minigrid", n=3, steps=60, eval_every=20, eval_episodes=4, checkpoint_every=20,
             num_envs=2, buffer_size=40, batch_size=8)
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class Killed(BaseException):
    """Raised where the process would die. Unlike a SIGKILL, Python's clean-up (``finally``,
    closing files) still runs; the slow tests kill real processes."""


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def _summary(path: Path) -> dict:
    summary = json.loads(path.read_text())
    return {k: v for k, v in summary.items() if k not in ("wall_s", "compile_s")}


def _same_run(out: Path, reference: Path) -> None:
    assert _rows(out / "metrics.csv") == _rows(reference / "metrics.csv")
    assert _summary(out / "summary.json") == _summary(reference / "summary.json")


def _fail_commit(monkeypatch, step: int, error: BaseException) -> None:
    """Orbax's commit of checkpoint ``step`` (the rename of its finished temporary directory,
    orbax's ``AtomicRenameTemporaryPath.finalize``) raises ``error`` instead."""
    real = atomicity.AtomicRenameTemporaryPath.finalize

    async def finalize(self):
        if self._final_path.name == str(step):
            raise error
        return await real(self)

    monkeypatch.setattr(atomicity.AtomicRenameTemporaryPath, "finalize", finalize)


def _notes(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "run"
    out.mkdir()
    run_experiment(resolve(Config(**SMALL)), out)
    return out


def test_plan_of_each_state(tmp_path):
    cfg = resolve(Config(**SMALL))
    run = tmp_path / "run"
    for resume in (False, True):
        assert plan_run(cfg, run, resume) == "start"
    run.mkdir()
    (run / "run.lock").write_text("1 host\n")
    assert plan_run(cfg, run, True) == "start"  # killed during start-up: taken over
    (run / "config.json").write_text(json.dumps(config_to_dict(cfg)))
    for resume in (False, True):  # killed before its first checkpoint: started again
        assert plan_run(cfg, run, resume) == "start"
    with pytest.raises(RunDirError, match=r"holds a run with steps=60, not steps=80"):
        plan_run(resolve(Config(**dict(SMALL, steps=80))), run, False)
    (run / "checkpoints" / "2").mkdir(parents=True)
    assert plan_run(cfg, run, True) == "resume"
    with pytest.raises(RunDirError, match=r"already exists, with a run stopped at checkpoint 2; "
                                          r"add resume=true"):
        plan_run(cfg, run, False)
    (run / "summary.json").write_text("{}")
    assert plan_run(cfg, run, True) == "finished"
    with pytest.raises(RunDirError, match="already exists, with a finished run"):
        plan_run(cfg, run, False)
    (run / "config.json").unlink()
    with pytest.raises(RunDirError, match="already exists and holds no run"):
        plan_run(cfg, run, True)


@pytest.mark.slow
def test_every_fault_in_turn_then_the_run_ends_as_an_uninterrupted_one(tmp_path, reference,
                                                                      monkeypatch, capsys,
                                                                      fail_write):
    """Killed in its first checkpoint's commit: the same command starts the run again. Then a
    write of metrics.csv, of a checkpoint and of summary.json fails in turn (a full disk): each
    stops the run naming the file and leaves what was written before intact; resume=true goes
    on, skipping the half-written checkpoint and saying so in one line."""
    cfg = resolve(Config(**SMALL))
    out = tmp_path / "run"
    out.mkdir()
    full = _rows(reference / "metrics.csv")  # four calls; a checkpoint after each
    with monkeypatch.context() as m:
        _fail_commit(m, 1, Killed())
        with pytest.raises(Killed):
            run_experiment(cfg, out)
    assert run_state(out) == STARTED and _rows(out / "metrics.csv") == full[:1]
    assert plan_run(cfg, out, resume=False) == plan_run(cfg, out, resume=True) == "start"
    with monkeypatch.context() as m:
        fail_write(m, "/metrics.csv", 3)  # the third call's row, half written
        with pytest.raises(WriteError, match=rf"could not write {out}/metrics\.csv: No space"):
            run_experiment(cfg, out)  # the same command again
    assert _notes(capsys) == [f"note: checkpoint 1 in {out}/checkpoints was not finished (the run "
                              "stopped while writing it) and was removed; the run starts from "
                              "the beginning"]
    assert _rows(out / "metrics.csv") == full[:2] and checkpoint_steps(out) == [1, 2]
    with monkeypatch.context() as m:
        _fail_commit(m, 3, ENOSPC)
        with pytest.raises(WriteError, match=rf"could not write {out}/checkpoints/3: No space"):
            run_experiment(cfg, out, resume=True)
    assert _rows(out / "metrics.csv") == full[:3] and checkpoint_steps(out) == [1, 2]
    assert (out / "checkpoints" / "3.orbax-checkpoint-tmp").is_dir()
    with monkeypatch.context() as m:
        fail_write(m, ".summary.json.tmp", 1)
        with pytest.raises(WriteError, match=rf"could not write {out}/summary\.json: No space"):
            run_experiment(cfg, out, resume=True)
    assert _notes(capsys) == [f"note: checkpoint 3 in {out}/checkpoints was not finished (the run "
                              "stopped while writing it) and was removed; resuming from "
                              "checkpoint 2"]
    assert not (out / "summary.json").exists() and not (out / ".summary.json.tmp").exists()
    # metrics.csv must hold every row before the checkpoint; checked before any compiling
    text = (out / "metrics.csv").read_text()
    (out / "metrics.csv").write_text("".join(text.splitlines(keepends=True)[:4]))
    with pytest.raises(RunError, match=r"metrics\.csv holds 3 rows before checkpoint 4, not the 4"):
        run_experiment(cfg, out, resume=True)
    (out / "metrics.csv").write_text(text)
    run_experiment(cfg, out, resume=True)
    _same_run(out, reference)


# runs a script's main() with argv[2:], then prints its exit status and the top-level modules
# it loaded
LOADED_AFTER = """
import json, runpy, sys
sys.argv = sys.argv[1:]
try:
    runpy.run_path(sys.argv[0], run_name="__main__")
except SystemExit as exit:
    print("EXIT", exit.code)
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
"""


def test_a_second_process_is_refused_at_once(tmp_path):
    """run.py on a run directory, and sweep.py on a sweep, that another process holds: exit 2
    with one line naming the holder, before JAX loads, and nothing written."""
    run, root = tmp_path / "run", tmp_path / "sweep"
    args = [f"{k}={v}" for k, v in SMALL.items()]
    with RunLock(run), RunLock(root):
        before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
        for command in (RUN + args + [f"out={run}", "resume=true"],
                        SWEEP + [f"out={root}", "ns=3", "steps=20"]):
            proc = subprocess.run([sys.executable, "-c", LOADED_AFTER, *command[1:]],
                                  capture_output=True, text=True, timeout=120)
            lines = proc.stderr.strip().splitlines()
            assert "EXIT 2" in proc.stdout and len(lines) == 1, (proc.stdout, proc.stderr)
            assert lines[0].startswith("error: ") and f"in use by process {os.getpid()}" in lines[0]
            loaded = json.loads(proc.stdout.splitlines()[-1])
            assert not {"jax", "orbax", "flax"} & set(loaded), loaded
        assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


# --- real processes, killed with SIGKILL -------------------------------------------------------

KILL_ARGS = ["env=minigrid", "n=3", "steps=100", "eval_every=10", "eval_episodes=2",
             "checkpoint_every=30", "num_envs=2", "buffer_size=40", "batch_size=8"]
# the command in argv[1:], SIGKILLed by itself inside the first checkpoint commit it makes
# (orbax has written the checkpoint's files into its temporary directory, not renamed it yet)
KILL_IN_COMMIT = """
import os, runpy, signal, sys
from orbax.checkpoint._src.path import atomicity
async def finalize(self):
    os.kill(os.getpid(), signal.SIGKILL)
atomicity.AtomicRenameTemporaryPath.finalize = finalize
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


@pytest.fixture(scope="module")
def kill_env(tmp_path_factory):
    """The environment of the killed processes: a compile cache of their own (a process killed
    while writing an entry may leave it torn; JAX then warns and compiles again)."""
    cache = tmp_path_factory.mktemp("kill-cache")
    return dict(os.environ, OFFZERO_COMPILE_CACHE=str(cache))


def _kill_at(command: list[str], out: Path, moment: tuple, env: dict, cells=("",)) -> tuple:
    """Runs ``command`` and SIGKILLs it at ``moment``:

    - ``("start", delay)``: ``delay`` seconds after launch;
    - ``("file", pattern, delay)``: ``delay`` after a file matching ``pattern`` appears in ``out``;
    - ``("step", name, step, delay)``: ``delay`` after a progress line of ``name`` reports
      ``train_step >= step`` (or after the last line, if none does);
    - ``("commit",)``: inside its first checkpoint commit.

    Returns ``(moment, how it ended, the states of out/<cell> for cells)``."""
    if moment[0] == "commit":
        command = [sys.executable, "-c", KILL_IN_COMMIT, *command[1:]]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)
    try:
        if moment[0] == "step":
            for line in proc.stdout:
                step = re.search(rf"{moment[1]}.* train_step=(\d+)/", line)
                if step and int(step.group(1)) >= moment[2]:
                    break
        elif moment[0] == "file":  # polled every millisecond
            while proc.poll() is None and not any(out.glob(moment[1])):
                time.sleep(0.001)
        if moment[0] != "commit":
            time.sleep(moment[-1])
            proc.send_signal(signal.SIGKILL)
    finally:
        proc.communicate(timeout=600)
    ended = "killed" if proc.returncode == -signal.SIGKILL else f"exit {proc.returncode}"
    return moment, ended, *(run_state(out / cell) for cell in cells)


def _moments(rng: random.Random, name: str, steps: int) -> list[tuple]:
    """Start-up (as the lock appears, as config.json appears, a random time after launch), the
    first checkpoint commit, random times after three random, increasing train steps of
    ``name`` (mid-call, between calls, while saving), as an unfinished checkpoint appears, and a
    checkpoint commit again."""
    at = sorted(rng.randrange(steps * 4 // 5) for _ in range(3))
    return [("file", "run.lock", 0.0), ("file", "config.json", rng.uniform(0.0, 0.05)),
            ("commit",), ("start", rng.uniform(0.0, 3.0)),
            *[("step", name, step, rng.uniform(0.0, 0.3)) for step in at],
            ("file", "checkpoints/*.orbax-checkpoint-tmp", 0.0), ("commit",)]


@pytest.fixture(scope="module")
def run_reference(tmp_path_factory, kill_env):
    """An uninterrupted run.py run of ``KILL_ARGS``."""
    out = tmp_path_factory.mktemp("kill") / "reference"
    proc = subprocess.run(RUN + KILL_ARGS + [f"out={out}"], capture_output=True, text=True,
                          timeout=600, env=kill_env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.mark.slow
def test_run_killed_at_random_moments_ends_as_an_uninterrupted_run(tmp_path, kill_env,
                                                                  run_reference):
    """run.py SIGKILLed at several moments, start-up and checkpoint commits included; after each
    kill the same command (with resume=true; before the first checkpoint also without) goes on,
    and the run ends with the metrics and summary of an uninterrupted run."""
    out = tmp_path / "run"
    command = RUN + KILL_ARGS + [f"out={out}"]
    rng = random.Random(20)
    log = []
    for moment in _moments(rng, "minigrid-3-muzero", 100):
        fresh = not log or log[-1][2] in (NEW, STARTED) and rng.random() < 0.5
        log.append(_kill_at(command + ([] if fresh else ["resume=true"]), out, moment, kill_env))
        if moment == ("commit",) and log[-1][1] == "killed":
            assert any(out.glob("checkpoints/*.orbax-checkpoint-tmp")), log
    newest = checkpoint_steps(out)
    proc = subprocess.run(command + ["resume=true"], capture_output=True, text=True, timeout=600,
                          env=kill_env)
    assert proc.returncode == 0, (log, proc.stderr[-2000:])
    print(*log, sep="\n")
    _same_run(out, run_reference)
    if log[-1][1] == "killed":  # in a commit: that checkpoint is skipped, in one line
        notes = [line for line in proc.stderr.splitlines() if "was not finished" in line]
        assert len(notes) == 1 and notes[0].endswith(f"resuming from checkpoint {newest[-1]}")


@pytest.mark.slow
def test_sweep_killed_at_random_moments_continues_every_unfinished_cell(tmp_path, kill_env):
    """sweep.py over two cells SIGKILLed at several moments; the same command, run again each
    time, continues the unfinished cell, skips the finished one, and every cell ends as in an
    uninterrupted sweep."""
    args = ["envs=minigrid", "ns=3,4", "variants=muzero", "steps=40", "eval_every=10",
            "eval_episodes=2", "checkpoint_every=20", "num_envs=2", "buffer_size=40",
            "batch_size=8"]
    reference = tmp_path / "reference"
    proc = subprocess.run(SWEEP + args + [f"out={reference}"], capture_output=True, text=True,
                          timeout=600, env=kill_env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = tmp_path / "sweep"
    command = SWEEP + args + [f"out={out}"]
    rng = random.Random(5)
    cells = ("minigrid-3", "minigrid-4")
    # start-up, a random step of each cell, a checkpoint commit (fewer: every start compiles)
    moments = [("file", "run.lock", 0.0), ("file", "minigrid-*/config.json", rng.uniform(0, 0.05)),
               *[("step", cell, rng.randrange(32), rng.uniform(0.0, 0.3)) for cell in cells],
               ("commit",)]
    log = [_kill_at(command, out, moment, kill_env, cells) for moment in moments]
    finished = {cell: (out / cell / "summary.json").read_bytes() for cell in cells
                if run_state(out / cell) == FINISHED}
    proc = subprocess.run(command, capture_output=True, text=True, timeout=600, env=kill_env)
    assert proc.returncode == 0, (log, proc.stderr[-2000:])
    print(*log, proc.stdout, sep="\n")
    for cell in cells:
        _same_run(out / cell, reference / cell)
    for cell, summary in finished.items():  # skipped, untouched
        assert f"{out / cell}: finished, skipped" in proc.stdout
        assert (out / cell / "summary.json").read_bytes() == summary


@pytest.mark.slow
def test_a_write_refused_by_the_os_stops_the_run_and_resume_continues(tmp_path, kill_env,
                                                                      run_reference):
    """A real failing write: run.py under a file-size limit (RLIMIT_FSIZE, SIGXFSZ ignored, so
    a write past it fails with EFBIG as on a full disk) stops at its first checkpoint with one
    line naming it; without the limit, resume=true ends as an uninterrupted run."""
    import resource

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (8000, 8000))  # checkpoints have larger files

    out = tmp_path / "run"
    command = RUN + KILL_ARGS + [f"out={out}"]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=600, env=kill_env,
                          preexec_fn=limit)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert proc.returncode == 1 and len(errors) == 1, proc.stderr[-3000:]
    assert errors[0].startswith(f"error: could not write {out}/checkpoints/3: "), errors
    assert "resume=true continues" in errors[0]
    assert run_state(out) == STARTED and _rows(out / "metrics.csv") == _rows(
        run_reference / "metrics.csv")[:3]
    proc = subprocess.run(command + ["resume=true"], capture_output=True, text=True, timeout=600,
                          env=kill_env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _same_run(out, run_reference)
