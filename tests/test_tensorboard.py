"""tensorboard=true: event files beside metrics.csv, one series per (variant, seed), every step
once however the run stopped and resumed (offzero.tblog)."""

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from offzero.tblog import DIRNAME, NOT_SCALARS

ROOT = Path(__file__).parents[1]
EXTRA = ('the .[tensorboard] extra is not installed (pip install -e ".[tensorboard]"): '
         "tensorboardX writes the files, tensorboard reads them back")
needs_extra = pytest.mark.skipif(
    not all(importlib.util.find_spec(m) for m in ("tensorboardX", "tensorboard")), reason=EXTRA)


def read_events(directory: Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value)] of every scalar in ``directory``'s event files, read by
    TensorBoard's own loader, duplicates and all (no purging of "orphaned" steps)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(directory), size_guidance={"scalars": 0},
                           purge_orphaned_data=False)
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def csv_series(rows: list[dict]) -> dict[str, list[tuple[int, float]]]:
    tags = [k for k in rows[0] if k not in NOT_SCALARS]
    return {t: [(int(r["train_step"]), float(r[t])) for r in rows] for t in tags}


def assert_events_match(run: Path, skip_values: tuple[str, ...] = ()) -> None:
    """Every point of ``run``'s metrics.csv in its event files, each step once, with its value
    (but for the tags ``skip_values``)."""
    rows = list(csv.DictReader(open(run / "metrics.csv", newline="")))
    keys = sorted({(r["variant"], int(r["seed"])) for r in rows})
    dirs = sorted(p.relative_to(run / DIRNAME) for p in (run / DIRNAME).glob("*/*"))
    assert dirs == [Path(v) / f"seed_{s}" for v, s in keys]
    for v, s in keys:
        want = csv_series([r for r in rows if (r["variant"], int(r["seed"])) == (v, s)])
        got = read_events(run / DIRNAME / v / f"seed_{s}")
        assert sorted(got) == sorted(want)
        for tag, points in want.items():
            assert [p[0] for p in got[tag]] == [p[0] for p in points], tag  # each step once
            if tag not in skip_values:
                assert [p[1] for p in got[tag]] == pytest.approx([p[1] for p in points],
                                                                 rel=1e-6, abs=1e-6), tag


@pytest.mark.parametrize("script", ["run.py", "sweep.py"])
def test_without_the_extra_one_line_exit_2_nothing_written(tmp_path, script):
    """tensorboardX hidden from the import system, as when the extra is not installed."""
    out = tmp_path / "run"
    code = (f"import runpy, sys\nsys.modules['tensorboardX'] = None\n"
            f"sys.argv = ['{script}', 'tensorboard=true', 'out={out}']\n"
            f"runpy.run_path('experiments/{script}', run_name='__main__')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: tensorboard=true needs"), lines
    assert 'pip install -e ".[tensorboard]"' in lines[0]
    assert not out.exists()


def _row(seed: int, i: int, variant: str = "muzero") -> dict:
    return dict(variant=variant, seed=seed, eval_index=i, train_step=10 * (i + 1),
                env_steps=7 * i, eval_return=float(i) / 3, loss=1.0 / (i + 1))


@needs_extra
def test_reopened_log_adds_only_the_points_that_are_missing(tmp_path):
    """A process that wrote 3 evaluations past its checkpoint at 2 and one whose last record was
    cut by a kill: the next process writes every (tag, step) exactly once."""
    from offzero.tblog import EventLog

    rows = [_row(s, i, v) for i in range(5) for v in ("muzero", "decay") for s in (0, 1)]
    log = EventLog(tmp_path, [])
    log.append(rows[:12])  # evaluations 0..2 of all four series
    log.close()
    cut = next((tmp_path / "decay" / "seed_1").glob("events.out.tfevents.*"))
    cut.write_bytes(cut.read_bytes()[:-9])  # the last record of decay/seed_1 torn
    log = EventLog(tmp_path, rows[:8])  # resumed from the checkpoint after evaluation 1
    log.append(rows[8:])  # evaluations 2..4 again: 2 is in the files, but for the torn record
    log.close()
    for v in ("muzero", "decay"):
        for s in (0, 1):
            directory = tmp_path / v / f"seed_{s}"
            assert len(list(directory.glob("events.out.tfevents.*"))) == 2
            want = csv_series([r for r in rows if (r["variant"], r["seed"]) == (v, s)])
            got = read_events(directory)
            assert got.keys() == want.keys()
            for tag in want:
                assert [p[0] for p in got[tag]] == [10, 20, 30, 40, 50], (v, s, tag)
                assert [p[1] for p in got[tag]] == pytest.approx([p[1] for p in want[tag]])


@pytest.mark.slow
@needs_extra
def test_run_killed_and_resumed_has_every_metrics_csv_point_once(tmp_path):
    from offzero.config import Config, resolve
    from offzero.experiment import run_experiment

    cfg = resolve(Config(env="minigrid", n=3, steps=60, eval_every=20, eval_episodes=4,
                         checkpoint_every=20, num_envs=2, buffer_size=40, batch_size=8, seeds=2,
                         tensorboard=True))
    run = tmp_path / "run"
    run.mkdir()

    def kill_after_first_call(p):
        if not p.get("compiled"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, run, progress=kill_after_first_call)
    assert_events_match(run)  # the first evaluation, flushed before the kill
    run_experiment(cfg, run, resume=True)
    assert_events_match(run)
    rows = list(csv.DictReader(open(run / "metrics.csv", newline="")))
    assert {"eval_return", "loss", "wall_s"} <= set(rows[0])
    assert {int(r["eval_index"]) for r in rows} == set(range(len(rows) // 2))  # 2 seeds, all calls
    assert min(int(r["train_step"]) for r in rows[-2:]) >= 60
