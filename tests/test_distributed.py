"""A run over two local processes (jax.distributed on the loopback address) equals a one-process
run; bad cluster keys are one-line errors that write nothing."""

import csv
import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

RUN = str(Path(__file__).parents[1] / "experiments" / "run.py")
ARGS = ["env=minigrid", "n=3", "steps=40", "eval_every=20", "eval_episodes=4", "num_envs=2",
        "buffer_size=40", "batch_size=8", "seeds=2"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rows(path):
    with open(path / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_two_process_run_equals_one_process_run(tmp_path):
    cluster = [f"coordinator=127.0.0.1:{_free_port()}", "num_processes=2"]
    procs = [subprocess.Popen([sys.executable, RUN, *ARGS, f"out={tmp_path / 'two'}", *cluster,
                               f"process_id={i}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    one = subprocess.run([sys.executable, RUN, *ARGS, f"out={tmp_path / 'one'}"],
                         capture_output=True, text=True, timeout=600)
    assert one.returncode == 0, one.stderr[-2000:]
    # process 0 alone reports and writes the files; both wrote their checkpoint shards
    assert "final eval return" in outs[0][0] and "final eval return" not in outs[1][0]
    a, b = _rows(tmp_path / "one"), _rows(tmp_path / "two")
    assert len(a) == len(b) == 6
    for x, y in zip(a, b, strict=True):
        for key in ("variant", "seed", "eval_index", "train_step", "env_steps", "eval_return"):
            assert x[key] == y[key], key
        for key in ("loss", "value_loss", "reward_loss", "policy_loss"):
            # the partitioned program may reassociate float sums: ~1e-7 relative
            np.testing.assert_allclose(float(x[key]), float(y[key]), rtol=1e-5, err_msg=key)
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["final_return"]["per_seed"] == json.loads(
        (tmp_path / "one" / "summary.json").read_text())["final_return"]["per_seed"]
    assert (tmp_path / "two" / "checkpoints" / "latest.json").exists()


@pytest.mark.parametrize("keys, message", [
    (["num_processes=2"], "need coordinator"),
    (["coordinator=localhost", "num_processes=2"], "host:port"),
    (["coordinator=127.0.0.1:1", "num_processes=2", "process_id=2"], "out of range"),
    (["coordinator=127.0.0.1:1", "num_processes=x"], "num_processes: Value 'x'"),
])
def test_bad_cluster_keys(tmp_path, keys, message):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, RUN, *ARGS, f"out={out}", *keys],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not out.exists()


def test_cluster_run_needs_out():
    proc = subprocess.run([sys.executable, RUN, *ARGS, "coordinator=127.0.0.1:1",
                           "num_processes=2"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "needs out=" in proc.stderr


@pytest.mark.parametrize("keys, message", [
    (["num_processes=x"], "num_processes: Value 'x' of type 'str' could not be converted"),
    (["coordinator=localhost", "num_processes=2"], "host:port"),
])
def test_sweep_bad_cluster_keys(tmp_path, keys, message):
    sweep = str(Path(__file__).parents[1] / "experiments" / "sweep.py")
    out = tmp_path / "sweep"
    proc = subprocess.run([sys.executable, sweep, f"out={out}", "ns=3", "steps=20", *keys],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not out.exists()
