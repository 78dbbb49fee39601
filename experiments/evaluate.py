"""Evaluate a run again from its newest checkpoint, with more test games or without test noise.

    python experiments/evaluate.py RUN_DIR [eval_episodes=256] [eval_noise=false] [out=FILE]

RUN_DIR is a ``run.py`` run or a ``sweep.py`` cell. Every seed (and variant) is restored from the
newest checkpoint and plays ``eval_episodes`` test games at temperature 0 with the run's own
config; only the evaluation keys below may change. Prints, per variant, the mean over seeds of
the test return (TicTacToe: also the win / draw / loss rates and the paper's muzero_reward and
opponent_reward). ``out=FILE`` also writes every per-seed figure as JSON; an existing file is
never overwritten. The test games use keys of their own (so they differ from the run's test
games) unless ``same_keys=true``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

# Typed defaults; None: the run's own value (from its config.json).
EVAL_KEYS = {"eval_episodes": None, "eval_noise": None, "eval_seed": 0, "same_keys": False,
             "out": ""}
TYPES = {"eval_episodes": 1, "eval_noise": True}
EVAL_HELP = {
    "eval_episodes": "test games per seed (and variant); default: the run's",
    "eval_noise": "root Dirichlet noise in the test games (muzero-general adds it too); "
                  "default: the run's",
    "eval_seed": "which set of test-game keys (any integer; 0 by default)",
    "same_keys": "use the keys of the run's own evaluation at that checkpoint instead (with the "
                 "run's eval_episodes and eval_noise this reproduces its last metrics rows)",
    "out": "also write the figures as JSON to this file (never overwritten)",
}
# Test-game keys: fold_in(seed key, EVAL_KEY_OFFSET + eval_seed), apart from the run's own
# evaluation keys (offzero.experiment.evaluation_keys) unless same_keys=true.
EVAL_KEY_OFFSET = 1_000_000


def _help() -> str:
    lines = [__doc__.strip(), "", "keys (default):"]
    for key, meaning in EVAL_HELP.items():
        default = "run's" if EVAL_KEYS[key] is None else str(EVAL_KEYS[key]) or "-"
        lines.append(f"  {key:<14} {default:<6} {meaning}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help", "help") for a in argv):
        print(_help())
        return 0
    if not argv or "=" in argv[0]:
        print("error: the first argument is the run directory (see --help)", file=sys.stderr)
        return 2
    from offzero.config import ConfigError
    from offzero.experiment import run_variants, saved_run_config
    from offzero.overrides import convert_value

    run_dir, opts = Path(argv[0]), dict(EVAL_KEYS)
    try:
        for arg in argv[1:]:
            key, sep, value = arg.partition("=")
            if not sep:
                raise ConfigError(f"'{arg}' has no value; write key=value (keys: see --help)")
            if key not in EVAL_KEYS:
                raise ConfigError(f"unknown key {key!r}; allowed: {', '.join(EVAL_KEYS)}")
            opts[key] = convert_value(key, value, TYPES.get(key, EVAL_KEYS[key]))
        if opts["eval_episodes"] is not None and opts["eval_episodes"] < 1:
            raise ConfigError(f"eval_episodes={opts['eval_episodes']} is out of range (>= 1)")
        if opts["out"] and Path(opts["out"]).exists():
            raise ConfigError(f"out={opts['out']} already exists; it is never overwritten")
        if not (run_dir / "config.json").exists() or not (run_dir / "checkpoints").exists():
            raise ConfigError(f"{run_dir} is not a run directory with checkpoints "
                              "(it needs config.json and checkpoints/)")
        cfg = saved_run_config(run_dir, **{k: opts[k] for k in TYPES if opts[k] is not None})
        variants = run_variants(run_dir)
    except (ConfigError, ValueError, TypeError, OSError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    from offzero.distributed import configure_cpu_devices

    try:
        configure_cpu_devices(cfg.cpu_devices, [cfg.seeds * len(variants)], 1)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    import jax
    import numpy as np

    from offzero.checkpoint import CheckpointError
    from offzero.distributed import put_global
    from offzero.experiment import evaluation_keys, per_entry, restore_newest

    try:
        trainer, runs, keys, call, state, sharding = restore_newest(cfg, run_dir, variants)
    except CheckpointError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if opts["same_keys"]:
        test_keys = evaluation_keys(keys, call - 1)
    else:
        test_keys = jax.vmap(lambda k: jax.random.fold_in(k, EVAL_KEY_OFFSET + opts["eval_seed"]))(
            keys)
    if sharding is not None:
        test_keys = put_global(test_keys, sharding)
    results = jax.tree.map(np.asarray, per_entry(trainer.evaluate, sharding)(state, test_keys))

    steps = np.asarray(state.train_step)
    report = {"run_dir": str(run_dir), "checkpoint": call, "eval_episodes": cfg.eval_episodes,
              "eval_noise": cfg.eval_noise, "eval_seed": opts["eval_seed"],
              "same_keys": opts["same_keys"], "variants": {}}
    print(f"{run_dir}: checkpoint {call}, train steps {int(steps.min())}-{int(steps.max())}, "
          f"{cfg.eval_episodes} test games per seed, eval_noise={cfg.eval_noise}")
    for variant in variants:
        idx = [i for i, r in enumerate(runs) if r.variant == variant]
        row = {name: {"per_seed": [float(x) for x in values[idx]],
                      "mean": float(values[idx].mean()), "std": float(values[idx].std())}
               for name, values in results.items()}
        row["seeds"] = [runs[i].seed for i in idx]
        report["variants"][variant] = row
        figures = "  ".join(f"{name} {row[name]['mean']:.3f}" for name in results)
        print(f"  {variant:<9} {len(idx)} seeds  {figures}")
    if opts["out"]:
        with open(opts["out"], "x") as fh:  # "x": never over an existing file
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
