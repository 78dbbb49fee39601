"""Evaluate a run again from its newest checkpoint, with more test games or without test noise.

    python experiments/evaluate.py RUN_DIR [eval_episodes=256] [eval_noise=false]
        [opponent=minimax] [eval_second=true] [out=FILE]

RUN_DIR is a ``run.py`` run or a ``sweep.py`` cell. Every seed (and variant) is restored from the
newest checkpoint and plays ``eval_episodes`` test games at temperature 0 with the run's own
config; only the evaluation keys below may change. Prints, per variant, the mean over seeds of
the test return (TicTacToe: also the win / draw / loss rates and the paper's muzero_reward and
opponent_reward; with ``eval_second=true`` the same per side, MuZero moving first and second;
``opponent=`` plays them against another opponent, e.g. perfect play). ``out=FILE`` also
writes every per-seed figure as JSON; an existing file is never overwritten. The test games use
keys of their own (so they differ from the run's test games) unless ``same_keys=true``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass

from offzero.cli import COMPILE_CACHE_HELP, guarded, help_text, wants_help
from offzero.config import ConfigError, key


@dataclass(frozen=True)
class EvalKeys:
    """evaluate.py's keys; ``None``: the run's own value (from its config.json)."""

    eval_episodes: int | None = key(None, "test games per seed (and variant); unset: the run's",
                                    group="evaluate", ge=1, units="games")
    eval_noise: bool | None = key(None, "root Dirichlet noise in the test games (muzero-general "
                                  "adds it too); unset: the run's", group="evaluate")
    opponent: str | None = key(None, "two-player test opponent (expert, random, minimax, "
                               "ply1..ply4; the run's config says which an env allows); unset: "
                               "the run's", group="evaluate")
    eval_second: bool | None = key(None, "two-player envs: also eval_episodes games with MuZero "
                                   "moving second; unset: the run's", group="evaluate")
    eval_seed: int = key(0, "which set of test-game keys (any integer)", group="evaluate")
    same_keys: bool = key(False, "use the keys of the run's own evaluation at that checkpoint "
                          "instead (with the run's eval_episodes and eval_noise this reproduces "
                          "its last metrics rows)", group="evaluate")
    out: str = key("", "also write the figures as JSON to this file (never overwritten)",
                   group="evaluate")
    compile_cache: str = key("", COMPILE_CACHE_HELP, group="evaluate")


# Test-game keys: fold_in(seed key, EVAL_KEY_OFFSET + eval_seed), apart from the run's own
# evaluation keys (offzero.experiment.evaluation_keys) unless same_keys=true.
EVAL_KEY_OFFSET = 1_000_000


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text(__doc__, EvalKeys))
        return 0
    return guarded(lambda: _main(argv))


def _main(argv: list[str]) -> int:
    from offzero.cli import open_run

    run_dir, opts, cfg, variants = open_run(argv, EvalKeys, lambda o: {
        k: getattr(o, k) for k in ("eval_episodes", "eval_noise", "opponent", "eval_second")
        if getattr(o, k) is not None})
    if opts.same_keys and cfg.eval_lanes > 0:
        raise ConfigError(f"same_keys=true replays the test games after a call, and {run_dir} "
                          f"played its test games inside the calls (eval_lanes={cfg.eval_lanes})")
    import jax
    import numpy as np

    from offzero.distributed import put_global
    from offzero.experiment import evaluation_keys, per_entry, restore_newest

    trainer, runs, keys, call, state, sharding = restore_newest(cfg, run_dir, variants)
    if opts.same_keys:
        test_keys = evaluation_keys(keys, call - 1)
    else:
        test_keys = jax.vmap(lambda k: jax.random.fold_in(k, EVAL_KEY_OFFSET + opts.eval_seed))(
            keys)
    if sharding is not None:
        test_keys = put_global(test_keys, sharding)
    results = jax.tree.map(np.asarray, per_entry(trainer.evaluate, sharding)(state, test_keys))

    steps = np.asarray(state.train_step)
    report = {"run_dir": str(run_dir), "checkpoint": call, "eval_episodes": cfg.eval_episodes,
              "eval_noise": cfg.eval_noise, "opponent": cfg.opponent,
              "eval_second": cfg.eval_second, "eval_seed": opts.eval_seed,
              "same_keys": opts.same_keys, "variants": {}}
    print(f"{run_dir}: checkpoint {call}, train steps {int(steps.min())}-{int(steps.max())}, "
          f"{cfg.eval_episodes} test games per seed, eval_noise={cfg.eval_noise}"
          + (f", opponent={cfg.opponent}" if cfg.opponent else "")
          + (" (and as many moving second)" if cfg.eval_second else ""))
    for variant in variants:
        idx = [i for i, r in enumerate(runs) if r.variant == variant]
        row = {name: {"per_seed": [float(x) for x in values[idx]],
                      "mean": float(values[idx].mean()), "std": float(values[idx].std())}
               for name, values in results.items()}
        row["seeds"] = [runs[i].seed for i in idx]
        report["variants"][variant] = row
        figures = "  ".join(f"{name} {row[name]['mean']:.3f}" for name in results)
        print(f"  {variant:<9} {len(idx)} seeds  {figures}")
    if opts.out:
        with open(opts.out, "x") as fh:  # "x": never over an existing file
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
