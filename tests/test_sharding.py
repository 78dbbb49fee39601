"""The seed axis sharded over two (forced host) devices gives the unsharded run's numbers."""

import csv
import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = """
import sys
from pathlib import Path
import jax
from offzero.config import Config, resolve
from offzero.experiment import run_experiment
out = Path(sys.argv[1]); out.mkdir()
cfg = resolve(Config(env="minigrid", n=3, steps=40, eval_every=20, eval_episodes=4, num_envs=2,
                     buffer_size=40, batch_size=8, seeds=2, devices=int(sys.argv[2])))
run_experiment(cfg, out)
print(len(jax.devices()))
"""


def _run(tmp_path, name, devices, forced):
    env = dict(os.environ)
    if forced:
        env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / name), str(devices)],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(tmp_path / name / "metrics.csv", newline="") as fh:
        return int(proc.stdout.split()[-1]), list(csv.DictReader(fh))


@pytest.mark.slow
def test_sharded_run_equals_unsharded(tmp_path):
    n_one, one = _run(tmp_path, "one", 1, forced=False)
    n_two, two = _run(tmp_path, "two", 0, forced=True)
    assert (n_one, n_two) == (1, 2)
    assert len(one) == len(two) == 6
    for a, b in zip(one, two, strict=True):
        for key in ("seed", "train_step", "env_steps", "eval_return"):
            assert a[key] == b[key], key
        for key in ("loss", "value_loss", "reward_loss", "policy_loss"):
            # the partitioned program may reassociate float sums: ~1e-6 relative
            np.testing.assert_allclose(float(a[key]), float(b[key]), rtol=1e-5, err_msg=key)


@pytest.mark.parametrize("requested, entries, cores, accelerator, procs, expected", [
    (0, [10], 2, False, 1, 2),      # auto: one device per core
    (0, [1], 2, False, 1, 1),       # one seed cannot be split
    (0, [42, 36], 2, False, 1, 2),  # every program of a sweep splits
    (0, [42, 35], 2, False, 1, 1),  # one does not: XLA's default
    (0, [6], 4, False, 1, 3),       # the largest count that divides, below the cores
    (0, [10], 2, True, 1, 1),       # an accelerator: leave the CPU alone
    (0, [10], 2, False, 2, 1),      # several processes: one device each unless asked
    (1, [10], 2, False, 1, 1),      # off
    (2, [10], 8, False, 1, 2),      # explicit
])
def test_cpu_devices_rule(requested, entries, cores, accelerator, procs, expected):
    from offzero.distributed import cpu_devices_for
    assert cpu_devices_for(requested, entries, cores, accelerator, procs) == expected


def test_cpu_devices_explicit_must_divide():
    from offzero.distributed import cpu_devices_for
    with pytest.raises(ValueError, match="cpu_devices=4 does not divide the 10 seeds x variants"):
        cpu_devices_for(4, [10], 8, False)


def test_configure_cpu_devices_splits_the_cpu_before_jax_starts():
    code = ("import jax, os\n"
            "from offzero.distributed import configure_cpu_devices\n"
            "n = configure_cpu_devices(2, [4])\n"
            "print(n, len(jax.devices()), 'multi_thread_eigen=false' in os.environ['XLA_FLAGS'])")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["2", "2", "True"]
