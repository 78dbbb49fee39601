"""The run directory (offzero.rundir): its states, writes that a kill or a full disk cannot
half-do, and the lock that keeps a second process out."""

import errno
import os
import signal
import subprocess
import sys

import pytest

from offzero import rundir
from offzero.rundir import (
    CHECKPOINTED,
    FINISHED,
    NEW,
    STARTED,
    MetricsFile,
    RunDirError,
    RunLock,
    WriteError,
    check_not_in_use,
    checkpoint_steps,
    read_rows,
    run_state,
    write_atomic,
)


def test_run_state_of_each_stage(tmp_path):
    run = tmp_path / "run"
    assert run_state(run) == NEW
    run.mkdir()
    assert run_state(run) == NEW
    (run / "run.lock").write_text("1 host\n")
    (run / "checkpoints").mkdir()
    (run / ".config.json.tmp").write_text("{")  # a kill while writing config.json
    assert run_state(run) == NEW  # what a kill during start-up leaves
    (run / "config.json").write_text("{}")
    (run / "metrics.csv").write_text("variant\n")
    (run / "checkpoints" / "1.orbax-checkpoint-tmp").mkdir()
    assert run_state(run) == STARTED and checkpoint_steps(run) == []
    (run / "checkpoints" / "1").mkdir()
    assert run_state(run) == CHECKPOINTED and checkpoint_steps(run) == [1]
    (run / "summary.json").write_text("{}")
    assert run_state(run) == FINISHED
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert run_state(other) is None
    (other / "notes.txt").unlink()
    (other / "metrics.csv").write_text("precious\n")  # no config.json: not a run of ours
    assert run_state(other) is None


def test_metrics_rows_are_appended_whole(tmp_path, monkeypatch, fail_write):
    path = tmp_path / "metrics.csv"
    rows = [dict(variant="muzero", seed=0, eval_index=i, loss=0.5 * i) for i in range(3)]
    metrics = MetricsFile(path, [])
    metrics.append(rows[:1])
    fail_write(monkeypatch, "/metrics.csv", 1)
    with pytest.raises(WriteError, match=r"could not write .*metrics\.csv: No space left"):
        metrics.append(rows[1:])
    metrics.close()
    assert path.read_text() == "variant,seed,eval_index,loss\nmuzero,0,0,0.0\n"  # cut back
    # a resumed run starts the file again from the rows before its checkpoint, whole
    monkeypatch.undo()
    metrics = MetricsFile(path, rows[:2])
    metrics.append(rows[2:])
    metrics.close()
    assert [int(r["eval_index"]) for r in read_rows(path)] == [0, 1, 2]
    with open(path, "a") as fh:
        fh.write("muzero,0,3,1.")  # a kill in the middle of a row
    assert [int(r["eval_index"]) for r in read_rows(path)] == [0, 1, 2]


def test_a_failed_atomic_write_keeps_the_old_file(tmp_path, monkeypatch, fail_write):
    path = tmp_path / "summary.json"
    write_atomic(path, "old")
    fail_write(monkeypatch, ".summary.json.tmp", 1)
    with pytest.raises(WriteError, match=rf"could not write {path}: No space left on device"):
        write_atomic(path, "new" * 1000)
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["summary.json"]


def test_a_directory_is_used_by_one_process_at_a_time(tmp_path):
    run = tmp_path / "run"
    lock = RunLock(run)
    with pytest.raises(RunDirError, match=rf"{run} is in use by process {os.getpid()} on "):
        RunLock(run)
    with pytest.raises(RunDirError, match="is in use by process"):
        check_not_in_use(run)
    lock.release()
    check_not_in_use(run)
    with RunLock(run):
        pass


def test_the_lock_of_a_killed_process_does_not_block(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from offzero.rundir import RunLock; "
         "lock = RunLock(sys.argv[1]); print('locked', flush=True); time.sleep(600)", str(run)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunDirError, match=f"in use by process {holder.pid} "):
            check_not_in_use(run)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (run / "run.lock").read_text().split()[0] == str(holder.pid)  # left behind
    check_not_in_use(run)
    with RunLock(run):
        assert (run / "run.lock").read_text().split()[0] == str(os.getpid())


def test_a_filesystem_without_locks_runs_unguarded_and_says_so(tmp_path, monkeypatch, capsys):
    def no_locks(fd, operation):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(rundir.fcntl, "flock", no_locks)
    with RunLock(tmp_path / "run"):
        pass
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("note: cannot lock ") and "No locks" in err[0]
