"""Run a grid of experiments in as few compiled programs as possible.

    python experiments/sweep.py out=runs/table1 envs=minigrid ns=3,4,5,6
        variants=muzero,m0off,m0gb,m0offv,m0all,decay seeds=6 [any Config key=value]

One program per (env, n): every variant and seed of that cell is one entry of the vmapped axis.
A cell whose ``summary.json`` exists is skipped; one with a checkpoint but no summary is resumed;
any other is started from the beginning. So the same command, run again, continues a sweep that
was stopped at any moment. One sweep at a time uses ``out=`` (a lock, ``run.lock``). Every other
``key=value`` is a Config override applied to every cell (e.g. ``steps=2000``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

SWEEP_KEYS = {"out": "runs/sweep", "envs": "minigrid", "ns": "6",
              "variants": "muzero,m0off,m0gb,m0offv,m0all,decay",
              # a sweep over several processes/hosts, as run.py (README "Several hosts")
              "coordinator": "", "num_processes": 1, "process_id": 0}
SWEEP_HELP = {
    "out": "root directory; each (env, n) cell is written to OUT/<env>-<n> (':' written '-')",
    "envs": "comma-separated: cartpole, minigrid, tictactoe, pgx:<id>, gymnax:<id>, navix:<id>",
    "ns": "comma-separated MiniGrid sizes (ignored for the other games)",
    "variants": "comma-separated variants, vmapped in one program per cell "
                "(decay_vp is dropped outside cartpole)",
    "coordinator": "host:port of process 0 for a sweep over several processes/hosts (README)",
    "num_processes": "processes in that sweep (each runs this command with its process_id)",
    "process_id": "this process's index, 0..num_processes-1 (0 writes the files)",
}


def _help() -> str:
    lines = [__doc__.strip(), "", "sweep keys (default):"]
    for key, meaning in SWEEP_HELP.items():
        lines.append(f"  {key:<14} {str(SWEEP_KEYS[key]) or '-':<40} {meaning}")
    lines.append("Every other key is a Config key: `python experiments/run.py --help` lists them.")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help", "help") for a in argv):
        print(_help())
        return 0
    from offzero.config import ConfigError, game_of
    from offzero.overrides import convert_value, parse_overrides

    sweep = dict(SWEEP_KEYS)
    rest = []
    cells = []
    try:
        for arg in argv:
            key = arg.split("=", 1)[0]
            if key in sweep and "=" in arg:
                sweep[key] = convert_value(key, arg.split("=", 1)[1], SWEEP_KEYS[key])
            else:
                rest.append(arg)
        for env in sweep["envs"].split(","):
            ns = [int(n) for n in sweep["ns"].split(",")] if env == "minigrid" else [None]
            for n in ns:
                extra = [f"env={env}"] + ([f"n={n}"] if n is not None else [])
                variants = sweep["variants"].split(",")
                if "decay_vp" in variants and game_of(env) != "cartpole":
                    variants = [v for v in variants if v != "decay_vp"]
                # resolve() validates each variant for this env
                for v in variants:
                    parse_overrides(extra + rest + [f"variant={v}"])
                cfg, _ = parse_overrides(extra + rest + ["offpolicy=true"])
                cells.append((cfg, variants))
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from offzero.rundir import RunDirError, check_not_in_use

    try:  # a sweep in use is refused before JAX loads (its cells are checked later)
        check_not_in_use(Path(sweep["out"]))
    except RunDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    from offzero.distributed import barrier, configure_cpu_devices, initialize, is_primary

    try:
        # one device count for the whole process: it must suit every cell's program
        configure_cpu_devices(cells[0][0].cpu_devices if cells else 0,
                              [cfg.seeds * len(variants) for cfg, variants in cells],
                              sweep["num_processes"])
        initialize(sweep["coordinator"], sweep["num_processes"], sweep["process_id"])
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:  # library envs are made once here, so that a bad id is answered before any cell exists
        from offzero.train import env_from_config

        for cfg, _ in cells:
            if ":" in cfg.env:
                env_from_config(cfg)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from offzero.checkpoint import CheckpointError
    from offzero.experiment import RunError
    from offzero.rundir import RunLock, WriteError

    root = Path(sweep["out"])
    lock = None
    try:
        # every cell checked before any work, writing nothing; then the sweep's lock on root
        _check_cells(root, cells)
        barrier("sweep: cells checked")
        if is_primary():
            lock = RunLock(root)
        _run_cells(root, cells)
    except RunDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted; the same command continues the sweep in {root}", file=sys.stderr)
        return 130
    except CheckpointError as err:
        print(f"error: {err} (files left as they were)", file=sys.stderr)
        return 2
    except WriteError as err:
        print(f"error: {err}; the files written before it are intact, and the same command "
              "continues the sweep once the write can succeed", file=sys.stderr)
        return 1
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    finally:
        if lock is not None:
            lock.release()
    print(root)
    return 0


def _cell_dir(root: Path, cfg) -> Path:
    from offzero.config import env_slug

    return root / f"{env_slug(cfg.env)}-{cfg.n if cfg.env == 'minigrid' else 0}"


def _check_cells(root: Path, cells: list) -> None:
    """``RunDirError`` if the sweep or one of its unfinished cells is in use, or a cell holds
    something the sweep's command would not continue. Writes nothing."""
    from offzero.experiment import plan_run
    from offzero.rundir import FINISHED, check_not_in_use, run_state

    check_not_in_use(root)
    for cfg, _ in cells:
        cell = _cell_dir(root, cfg)
        if run_state(cell) != FINISHED:
            check_not_in_use(cell)
            plan_run(cfg, cell, resume=True)


def _run_cells(root: Path, cells: list) -> None:
    """Runs every cell in turn: a finished one (``summary.json``) is skipped, one with a
    checkpoint resumed, any other started from the beginning; each under its own lock."""
    from offzero.distributed import barrier, is_primary
    from offzero.experiment import plan_run, run_experiment
    from offzero.rundir import FINISHED, STARTED, RunLock, run_state

    for index, (cfg, variants) in enumerate(cells):
        cell = _cell_dir(root, cfg)
        state = run_state(cell)
        barrier(f"sweep: cell {index} inspected")  # every process decides before any writes
        if state == FINISHED:
            print(f"[sweep] {cell}: finished, skipped", flush=True)
            continue
        lock = RunLock(cell) if is_primary() else None
        barrier(f"sweep: cell {index} created")
        try:
            plan = plan_run(cfg, cell, resume=True)
            if state == STARTED and is_primary():
                print(f"[sweep] {cell}: stopped before its first checkpoint; starting it again",
                      flush=True)
            start = time.perf_counter()

            def progress(p, cell=cell, cfg=cfg):
                if p.get("compiled"):
                    print(f"[sweep] {cell.name} compiled in {p['compile_s']:.1f}s", flush=True)
                    return
                print(f"[sweep] {cell.name} train_step={p['train_step']}/{cfg.steps} "
                      f"eval_return={p['eval_return']:.2f} wall={p['wall_s']:.0f}s", flush=True)

            summary = run_experiment(cfg, cell, progress, resume=plan == "resume",
                                     variants=variants)
        finally:
            if lock is not None:
                lock.release()
        if is_primary():
            finals = {v: f"{s['final_return']['mean']:.2f}±{s['final_return']['std']:.2f}"
                      for v, s in summary["variants"].items()}
            print(f"[sweep] {cell}: {finals} ({time.perf_counter() - start:.0f}s)", flush=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
