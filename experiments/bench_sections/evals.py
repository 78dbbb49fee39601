"""``evals``: what evaluation points cost. The same ``run.py`` run (one game and variant, the
paper's steps unless ``evals_steps``) with one evaluation point and with 50
(``eval_every=steps/50``), once with the test games as a serial phase after each call (the
default) and once as lanes of self-play's search (``eval_lanes=T``, by default T = the game's
``eval_episodes``, the games the serial phase plays at once), in fresh processes. One point is
one call: ``eval_every`` = the steps plus ``updates_per_move`` times the longest game, the
warm-up the trainer allows for (training waits for the first finished game), so that no second
call of self-play without updates follows; the 50-point run's last call has at most one call
of such moves.

Each process runs with JAX's compile cache off, so each pays its own compilation, as a first
run does; the figures are its whole wall time and its wall time after the "compiled" line (the
training calls, their test games, checkpoints and the final summary). The four runs of a
repetition go one after another in a fixed order, ``evals_reps`` repetitions (3; quick 1);
medians are reported, every repetition kept in ``*_reps``. The ratios divide medians of this
section's own runs: 50 points over one, per mode, and lanes over the serial phase.

Quick: Cartpole, 1 seed, 600 train steps (the ratio says little there: short games).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Any

from bench_sections.common import CommonKeys, check_variants, command_line, machine, merge_json
from bench_sections.run import bench_run
from offzero.config import ENVS, ConfigError, key

ABOUT = "what evaluation points cost: 1 against 50, serial test games against eval_lanes"

MODES = ("serial", "lanes")


@dataclass(frozen=True)
class Keys:
    """The evals section's keys."""

    evals_game: str = key("cartpole", "the game (minigrid is 6x6)", group="evals", choices=ENVS)
    evals_variant: str = key("muzero", "the variant", group="evals")
    evals_seeds: int = key(1, "seeds of each run", group="evals", ge=1, units="seeds")
    evals_steps: int | None = key(None, "train steps of each run (unset: the paper's; quick 600)",
                                  group="evals", ge=50, units="train steps")
    evals_lanes: int | None = key(None, "eval_lanes= of the lanes runs (unset: the game's "
                                  "eval_episodes)", group="evals", ge=1, units="games")
    evals_reps: int | None = key(None, "repetitions of the four runs, median (unset: 3; quick 1)",
                                 group="evals", ge=1)


def check(keys: Keys) -> None:
    check_variants(keys.evals_variant, "evals_variant")
    if "," in keys.evals_variant:
        raise ConfigError("evals_variant: one variant")


def one_run(keys: Keys, steps: int | None, mode: str, points: int) -> dict[str, Any]:
    """One fresh ``run.py`` process of ``mode`` with ``points`` evaluation points."""
    from offzero.config import Config, resolve, updates_per_move
    from offzero.train import env_from_config

    cfg = resolve(Config(env=keys.evals_game, variant=keys.evals_variant,
                         **({"steps": steps} if steps else {}),
                         **({"n": 6} if keys.evals_game == "minigrid" else {})))
    lanes = (keys.evals_lanes or cfg.eval_episodes) if mode == "lanes" else 0
    one_call = cfg.steps + updates_per_move(cfg) * env_from_config(cfg).max_episode_steps
    every = one_call if points == 1 else cfg.steps // points
    extra = [f"variant={keys.evals_variant}", f"eval_every={every}",
             f"eval_lanes={lanes}",
             *(["n=6"] if keys.evals_game == "minigrid" else [])]
    r = bench_run(keys.evals_game, keys.evals_seeds, steps, extra)
    return dict(r, mode=mode, points=points, after_compiled_s=r["wall_s"] - r["compiled_s"])


def main(keys: Keys, common: CommonKeys) -> int:
    quick = common.quick
    steps = keys.evals_steps or (600 if quick else None)
    reps = keys.evals_reps or (1 if quick else 3)
    runs: dict[tuple[str, int], list[dict]] = {(m, p): [] for m in MODES for p in (1, 50)}
    head = f"{'rep':>3} {'mode':<7} {'points':>6} {'wall s':>8} {'after compiled s':>17}"
    print(head + "\n" + "-" * len(head), flush=True)
    for rep in range(reps):
        for (mode, points), done in runs.items():
            r = one_run(keys, steps, mode, points)
            done.append(r)
            print(f"{rep:>3} {mode:<7} {points:>6} {r['wall_s']:>8.1f} "
                  f"{r['after_compiled_s']:>17.1f}", flush=True)
    rows = []
    for done in runs.values():
        row = dict(done[0], reps=reps)
        for f in ("wall_s", "after_compiled_s", "compiled_s", "peak_rss_mb"):
            row[f"{f}_reps"] = [r[f] for r in done]
            row[f] = statistics.median(row[f"{f}_reps"])
        rows.append(row)
    med = {(r["mode"], r["points"]): r for r in rows}
    ratios = {}
    for f in ("wall_s", "after_compiled_s"):
        for mode in MODES:
            ratios[f"{mode}_50_over_1_{f}"] = med[mode, 50][f] / med[mode, 1][f]
        ratios[f"lanes_over_serial_50_{f}"] = med["lanes", 50][f] / med["serial", 50][f]
    print("\n".join(f"{k}: {v:.3f}" for k, v in ratios.items()), flush=True)
    merge_json(common.out, "evals", {
        "command": command_line(), "machine": machine(devices=False),
        "what": "run.py in fresh processes, compile cache off: one evaluation point (one "
                "call: eval_every = steps + the warm-up) against 50 (eval_every=steps/50), "
                "serial test games against eval_lanes; medians over `reps` repetitions of the "
                "four runs in a fixed order (each kept in *_reps); ratios of those medians",
        "results": rows, "ratios": ratios,
    })
    return 0
