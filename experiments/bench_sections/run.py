"""``run``: ``experiments/run.py`` itself, as a user runs it, in fresh processes per game (10
seeds). Start-up: seconds from process start to the "compiled" line (the training program
compiled: the first call starts at once, its first move trains as soon as a game has finished,
and the evaluation programs compile while it runs) and to the first progress line with a train
step > 0 (the end of the first call: an upper bound) of the paper's full-length run (the child
is stopped there), cold and warm:

* cold: ``OFFZERO_COMPILE_CACHE=off`` for the child, so nothing is loaded from an earlier run;
* warm: the same command with a fresh temporary compile cache: its first process (``fill``, a
  cold start that also writes the cache) fills it, then ``run_reps`` more load from it.

Then a whole run of ``run_steps`` train steps (cache off) for its wall time and peak RSS
(``ru_maxrss`` from ``wait4``). Each is repeated ``run_reps`` times (3; quick 1) in fresh
processes: medians are reported, every repetition is kept in ``*_reps``.

Quick: MiniGrid 6x6, 1 seed, 100 train steps, two processes: that short run whole in a fresh,
empty cache (the cold start, and the fill: nothing is there to load) and the same command again,
warm, stopped at its first train step.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
from dataclasses import dataclass
from typing import Any

from bench_sections.common import (
    MUZERO_GENERAL_HISTORY,
    RUN_PY,
    CommonKeys,
    check_variants,
    command_line,
    machine,
    merge_json,
    progress_counts,
    str_list,
    watch,
)
from offzero.config import ENVS, ConfigError, key

ABOUT = "run.py as a user runs it: cold and warm start to the first train step, wall, peak RSS"


@dataclass(frozen=True)
class Keys:
    """The run section's keys."""

    run_games: str = key("", "comma list of cartpole, minigrid, tictactoe (unset: all three; "
                         "quick minigrid)", group="run")
    run_variants: str = key("muzero", "comma list of variants", group="run")
    run_seeds: int | None = key(None, "seeds per run (unset: 10; quick 1)", group="run", ge=1,
                                units="seeds")
    run_steps: int | None = key(None, "train steps of the whole run (unset: 200; quick 100)",
                                group="run", ge=1, units="train steps")
    run_network: str = key("", "network= of every run (unset: each game's preset; fc: the "
                           "TicTacToe figures of docs/performance.md, measured when fc was its "
                           "preset)", group="run", choices=("", "fc", "resnet"))
    run_reps: int | None = key(None, "fresh-process repetitions per game and kind, median "
                               "(unset: 3; quick 1)", group="run", ge=1)


def check(keys: Keys) -> None:
    for g in str_list(keys.run_games):
        if g not in ENVS:
            raise ConfigError(f"run_games: unknown game '{g}'; one of {', '.join(ENVS)}")
    check_variants(keys.run_variants, "run_variants")


def bench_run(game: str, seeds: int, steps: int | None, extra: list[str],
              stop_at_first_step: bool = False, cache: str = "off") -> dict[str, Any]:
    """``run.py env=game seeds=S steps=...`` as a user runs it, in a fresh process: seconds from
    process start to the "compiled" line and to the first progress line showing a train step
    (an upper bound: the line comes at the end of the first compiled call), total wall time,
    and the child's peak RSS. ``steps=None``: the paper's; ``stop_at_first_step``: the child is
    stopped after the first train step (for the start-up time of a full-length run, whose first
    call is as long as the paper's schedule makes it); ``cache``: the child's
    ``OFFZERO_COMPILE_CACHE`` (off: cold)."""
    first_step = lambda line: (progress_counts(line) or (0, 0))[0] > 0
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, RUN_PY, f"env={game}", f"seeds={seeds}",
               *([f"steps={steps}"] if steps else []), f"out={os.path.join(tmp, 'run')}", *extra]
        child = watch(cmd, dict(os.environ, OFFZERO_COMPILE_CACHE=cache),
                      stop=first_step if stop_at_first_step else None)
    compiled_s = next((t for t, line in child.lines if "] compiled in " in line), None)
    first_step_s = next((t for t, line in child.lines if first_step(line)), None)
    if first_step_s is None or (child.status != 0 and not stop_at_first_step):
        raise SystemExit(f"{' '.join(cmd)} failed:\n{child.text()}")
    return {"game": game, "seeds": seeds, "steps": steps, "extra": extra,
            "stopped_at_first_step": stop_at_first_step,
            "compile_cache": "off" if cache == "off" else "temporary directory",
            "command": " ".join(["python", "experiments/run.py"] + cmd[2:-1 - len(extra)] + extra),
            "first_train_step_s": first_step_s, "compiled_s": compiled_s,
            "wall_s": child.wall_s, "peak_rss_mb": child.peak_rss_mb}


def _median_of(target: dict, prefix: str, runs: list[dict], fields: tuple[str, ...]) -> None:
    """``target[prefix + f]``: the median of ``f`` over ``runs``, and every value in ``*_reps``."""
    for f in fields:
        values = [r[f] for r in runs]
        target[f"{prefix}{f}_reps"] = values
        target[f"{prefix}{f}"] = statistics.median(values)


def bench_game(game: str, variant: str, seeds: int, steps: int, reps: int,
               quick: bool, network: str = "") -> dict[str, Any]:
    """One game and variant: the cold starts, the whole short runs and the warm starts (quick:
    one whole short run in a fresh, empty cache is the cold start and the fill)."""
    extra = ([f"variant={variant}"] + (["n=6"] if game == "minigrid" else [])
             + ([f"network={network}"] if network else []))
    start_steps = steps if quick else None  # quick: the start-up of the short command itself
    with tempfile.TemporaryDirectory() as cache:
        if quick:
            fill = bench_run(game, seeds, steps, extra, cache=cache)
            shorts = colds = [fill]
        else:
            shorts = [bench_run(game, seeds, steps, extra) for _ in range(reps)]
            colds = [bench_run(game, seeds, None, extra, stop_at_first_step=True)
                     for _ in range(reps)]
            fill = bench_run(game, seeds, None, extra, stop_at_first_step=True, cache=cache)
        warms = [bench_run(game, seeds, start_steps, extra, stop_at_first_step=True, cache=cache)
                 for _ in range(reps)]
    r = dict(shorts[0], reps=reps, startup_command=fill["command"],
             cold_cache="a fresh, empty cache (quick: the fill run)" if quick else "off")
    _median_of(r, "", colds, ("compiled_s", "first_train_step_s"))
    _median_of(r, "", shorts, ("wall_s", "peak_rss_mb"))
    _median_of(r, "warm_", warms, ("compiled_s", "first_train_step_s"))
    r["first_train_step_s_short_run"] = statistics.median(x["first_train_step_s"] for x in shorts)
    r["fill_compiled_s"], r["fill_first_train_step_s"] = fill["compiled_s"], fill["first_train_step_s"]
    r["warm_over_cold_first_train_step"] = r["warm_first_train_step_s"] / r["first_train_step_s"]
    return r


def main(keys: Keys, common: CommonKeys) -> int:
    quick = common.quick
    games = str_list(keys.run_games) or (["minigrid"] if quick else ["cartpole", "minigrid",
                                                                     "tictactoe"])
    seeds = keys.run_seeds or (1 if quick else 10)
    steps = keys.run_steps or (100 if quick else 200)
    reps = keys.run_reps or (1 if quick else 3)
    rows = []
    head = (f"{'game':<16} {'seeds':>5} {'steps':>6} {'compiled s':>10} {'1st call s':>10} "
            f"{'warm 1st s':>10} {'wall s':>8} {'peak RSS MB':>11}")
    print(head + "\n" + "-" * len(head), flush=True)
    for game in games:
        for variant in str_list(keys.run_variants):
            r = bench_game(game, variant, seeds, steps, reps, quick, keys.run_network)
            rows.append(r)
            print(f"{game + ' ' + variant:<16} {seeds:>5} {steps:>6} {r['compiled_s']:>10.1f} "
                  f"{r['first_train_step_s']:>10.1f} {r['warm_first_train_step_s']:>10.1f} "
                  f"{r['wall_s']:>8.1f} {r['peak_rss_mb']:>11,.0f}", flush=True)
    merge_json(common.out, "run", {
        "command": command_line(), "machine": machine(devices=False),
        "what": "experiments/run.py in fresh processes, medians over `reps` repetitions (each "
                "kept in *_reps): time to the 'compiled' line and to the first progress line "
                "with a train step > 0 (upper bound) of the paper's full-length run (quick: of "
                "the short run), stopped there, cold (OFFZERO_COMPILE_CACHE=off; quick: a fresh "
                "empty cache) and warm (a fresh temporary cache filled by one process first, "
                "fill_*); wall and peak RSS of a whole run of `steps` train steps (cache off; "
                "quick: the fill)",
        "history": {"muzero_general": MUZERO_GENERAL_HISTORY}, "results": rows,
    })
    return 0
