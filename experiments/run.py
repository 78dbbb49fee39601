"""Train offzero from the command line: ``python experiments/run.py env=minigrid n=6 variant=decay``.

Every key of ``offzero.config.Config`` can be set as ``key=value``; unset keys take the paper's
value for the chosen game. Runner keys: ``out=DIR`` (default ``runs/<env>-<n>-<variant>-<time>``,
``pgx:connect_four`` written ``pgx-connect_four``),
``print_config=true`` (print the resolved config and exit). ``--help`` lists every key.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

RUNNER_KEYS = {"out": "", "print_config": False, "resume": False,
               "coordinator": "", "num_processes": 1, "process_id": 0}
RUNNER_HELP = {
    "out": "run directory (default runs/<env>-<n>-<variant>-<timestamp>); another run's is "
           "never overwritten",
    "print_config": "print the resolved config as JSON and exit",
    "resume": "continue the run in out= from its newest checkpoint (same config; one with "
              "none is started again)",
    "coordinator": "host:port of process 0 for a run over several processes/hosts (README)",
    "num_processes": "processes in that run (each runs this command with its process_id)",
    "process_id": "this process's index, 0..num_processes-1 (0 writes the files)",
}


def _help() -> str:
    import inspect

    from offzero.config import Config

    source = inspect.getsource(Config).splitlines()
    comments = {}
    for line in source:
        stripped = line.strip()
        if ":" in stripped and "#" in stripped and not stripped.startswith("#"):
            comments[stripped.split(":")[0]] = stripped.split("#", 1)[1].strip()
    lines = [__doc__.strip(), "", "keys (default; 'preset' = the paper's value for the game):"]
    for f in dataclasses.fields(Config):
        if f.name.startswith("_"):
            continue
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        default = "preset" if default is None else default
        lines.append(f"  {f.name:<24} {str(default):<14} {comments.get(f.name, '')}")
    for key, meaning in RUNNER_HELP.items():
        lines.append(f"  {key:<24} {str(RUNNER_KEYS[key]) or '-':<14} {meaning}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help", "help") for a in argv):
        print(_help())
        return 0
    from offzero.config import ConfigError
    from offzero.overrides import config_to_dict, parse_overrides

    try:
        cfg, extras = parse_overrides(argv, RUNNER_KEYS)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if extras["print_config"]:
        print(json.dumps(config_to_dict(cfg), indent=2))
        return 0
    if extras["coordinator"] and not extras["out"]:
        print("error: a run over several processes needs out=<shared run directory>",
              file=sys.stderr)
        return 2
    from offzero.config import env_slug

    name = f"{env_slug(cfg.env)}-{cfg.n if cfg.env == 'minigrid' else 0}-{cfg.variant}"
    out = Path(extras["out"] or f"runs/{name}-{time.strftime('%Y%m%d-%H%M%S')}")
    if extras["resume"] and not extras["out"]:
        print("error: resume=true needs out=<run directory>", file=sys.stderr)
        return 2
    from offzero.rundir import RunDirError, check_not_in_use

    try:  # a directory in use is refused before JAX loads (checked again under the lock)
        check_not_in_use(out)
    except RunDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from offzero.distributed import barrier, configure_cpu_devices, initialize, is_primary

    try:
        configure_cpu_devices(cfg.cpu_devices, [cfg.seeds], extras["num_processes"])
        initialize(extras["coordinator"], extras["num_processes"], extras["process_id"])
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    try:  # a library env is made once here, so that a bad id is answered before out= exists
        if ":" in cfg.env:
            from offzero.train import env_from_config

            env_from_config(cfg)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    from offzero.checkpoint import CheckpointError
    from offzero.experiment import RunError, eta_seconds, run_experiment
    from offzero.rundir import WriteError, checkpoint_steps

    # Every process checks out= (writing nothing); then process 0 takes its lock (creating it)
    # and checks again, now that no other process can change it.
    claim = _claim(cfg, out, extras["resume"], check_only=True)
    barrier("run.py: out checked")
    if is_primary() and not isinstance(claim, int):
        claim = _claim(cfg, out, extras["resume"], check_only=False)
    barrier("run.py: out created")
    if isinstance(claim, int):
        return claim
    plan, lock = claim
    if plan == "finished":
        print(f"{out} holds a finished run; nothing left to do", file=sys.stderr)
        if is_primary():
            _print_summary(json.loads((out / "summary.json").read_text()), cfg, out)
        return 0

    use_bar = sys.stderr.isatty() and is_primary()
    bar = None
    if use_bar:
        from tqdm import tqdm

        bar = tqdm(total=cfg.steps, unit="step", desc=name)

    def progress(p: dict) -> None:
        if p.get("compiled"):  # once, when the training program is compiled and training starts
            message = f"[{name}] compiled in {p['compile_s']:.1f}s; training"
            if bar is None:
                print(message, flush=True)
            else:
                bar.write(message)
            return
        rate = p["train_step"] / max(p["wall_s"] - p["compile_s"], 1e-9)
        if bar is not None:
            bar.n = p["train_step"]
            bar.set_postfix(env_steps=p["env_steps"], eval_return=f"{p['eval_return']:.2f}",
                            steps_per_s=f"{rate:.1f}")
            bar.refresh()
        else:
            eta = eta_seconds(p["train_step"], cfg.steps, p["wall_s"] - p["compile_s"])
            print(f"[{name}] train_step={p['train_step']}/{cfg.steps} env_steps={p['env_steps']} "
                  f"eval_return={p['eval_return']:.2f} steps/s={rate:.1f} eta={eta:.0f}s",
                  flush=True)

    try:
        summary = run_experiment(cfg, out, progress, resume=plan == "resume")
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if checkpoint_steps(out):
            again = [a for a in argv if not a.startswith(("out=", "resume="))]
            print(f"interrupted: checkpoint saved in {out / 'checkpoints'}; continue with "
                  f"python experiments/run.py {' '.join(again)} out={out} resume=true",
                  file=sys.stderr)
        else:  # stopped while compiling: no checkpoint yet
            print(f"interrupted before the first checkpoint; the same command starts the run "
                  f"again in {out}", file=sys.stderr)
        return 130
    except CheckpointError as err:
        print(f"error: {err} (files left as they were)", file=sys.stderr)
        return 2
    except WriteError as err:
        print(f"error: {err}; the files written before it are intact, and the same command "
              "with resume=true continues the run once the write can succeed", file=sys.stderr)
        return 1
    except RunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    finally:
        if lock is not None:
            lock.release()
    if bar is not None:
        bar.close()
    if is_primary():
        _print_summary(summary, cfg, out)
    return 0


def _claim(cfg, out: Path, resume: bool, check_only: bool):
    """``(plan, lock)`` for running ``cfg`` in ``out`` (``offzero.experiment.plan_run``; the
    lock is None when ``check_only``, which writes nothing), or an exit status after a one-line
    error. Says in one line when the run is started again or started by resume=true."""
    from offzero.experiment import plan_run
    from offzero.rundir import NEW, STARTED, RunDirError, RunLock, check_not_in_use, run_state

    lock = None
    try:
        check_not_in_use(out)
        if not check_only:
            lock = RunLock(out)
        state, plan = run_state(out), plan_run(cfg, out, resume)
    except RunDirError as err:
        if lock is not None:
            lock.release()
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not check_only and state == STARTED:
        print(f"{out} holds a run stopped before its first checkpoint; starting it again from "
              "the beginning", file=sys.stderr)
    elif not check_only and state == NEW and resume:
        print(f"{out} holds no run yet; starting it", file=sys.stderr)
    return plan, lock


def _print_summary(summary: dict, cfg, out: Path) -> None:
    fr = summary["final_return"]
    print(f"final eval return: {fr['mean']:.2f} +- {fr['std']:.2f} over {cfg.seeds} seed(s); "
          f"wall {summary['wall_s']:.0f}s (compile {summary['compile_s']:.0f}s)")
    print(out)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
