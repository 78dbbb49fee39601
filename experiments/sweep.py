"""Run a grid of experiments in as few compiled programs as possible.

    python experiments/sweep.py out=runs/table1 envs=minigrid ns=3,4,5,6
        variants=muzero,m0off,m0gb,m0offv,m0all,decay seeds=6 [any Config key=value]

One program per (env, n): every variant and seed of that cell is one entry of the vmapped axis.
A cell whose ``summary.json`` exists is skipped; one with a checkpoint but no summary is resumed.
Every other ``key=value`` is a Config override applied to every cell (e.g. ``steps=2000``).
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
    from offzero.config import env_slug
    from offzero.experiment import run_experiment

    root = Path(sweep["out"])
    for index, (cfg, variants) in enumerate(cells):
        cell = root / f"{env_slug(cfg.env)}-{cfg.n if cfg.env == 'minigrid' else 0}"
        done = (cell / "summary.json").exists()
        resume = (cell / "checkpoints").exists() and (cell / "config.json").exists()
        barrier(f"sweep: cell {index} inspected")  # every process decides before any writes
        if done:
            print(f"[sweep] {cell}: finished, skipped", flush=True)
            continue
        if is_primary():
            cell.mkdir(parents=True, exist_ok=True)
        barrier(f"sweep: cell {index} created")
        start = time.perf_counter()

        def progress(p, cell=cell, cfg=cfg):
            if p.get("compiled"):
                print(f"[sweep] {cell.name} compiled in {p['compile_s']:.1f}s", flush=True)
                return
            print(f"[sweep] {cell.name} train_step={p['train_step']}/{cfg.steps} "
                  f"eval_return={p['eval_return']:.2f} wall={p['wall_s']:.0f}s", flush=True)

        summary = run_experiment(cfg, cell, progress, resume=resume, variants=variants)
        if not is_primary():
            continue
        finals = {v: f"{s['final_return']['mean']:.2f}±{s['final_return']['std']:.2f}"
                  for v, s in summary["variants"].items()}
        print(f"[sweep] {cell}: {finals} ({time.perf_counter() - start:.0f}s)", flush=True)
    print(root)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
