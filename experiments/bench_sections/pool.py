"""``pool``: pools the ``train*`` sections of several bench JSON files (repetitions made in
separate processes, e.g. 1 seed on XLA's device and 10 seeds on single-threaded devices): the
median train steps/s per seed of each (game, variant, seeds) over every repetition, and from
those the 10-vs-1-seed cost ratio where both were measured. ``pool_files`` unset: the ``out``
file itself (the train section this bench run wrote).
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass
from pathlib import Path

from bench_sections.common import CommonKeys, command_line, merge_json, str_list
from offzero.config import ConfigError, key

ABOUT = "medians over the train sections of several bench JSON files"


@dataclass(frozen=True)
class Keys:
    """The pool section's keys."""

    pool_files: str = key("", "comma list of bench JSON files with train sections (unset: the "
                          "out file)", group="pool")


def check(keys: Keys) -> None:
    for path in str_list(keys.pool_files):
        if not Path(path).is_file():
            raise ConfigError(f"pool_files: no file {path}")


def train_reps(files: list[str]) -> dict[tuple[str, str, int], list[float]]:
    """``{(game, variant, seeds): [train steps/s per seed, ...]}`` over every ``train*`` section
    of ``files``."""
    reps: dict[tuple[str, str, int], list[float]] = {}
    for path in files:
        with open(path) as f:
            data = json.load(f)
        for name, section in data.items():
            if not name.startswith("train"):
                continue
            for r in section["results"]:
                reps.setdefault((r["game"], r["variant"], r["seeds"]), []).append(
                    r["train_steps_per_s_per_seed"])
    return reps


def pool_rows(reps: dict[tuple[str, str, int], list[float]]) -> list[dict]:
    """One row per (game, variant): the median per seed count, and the 10-vs-1 cost."""
    rows = []
    for game, variant in sorted({(g, v) for g, v, _ in reps}):
        by_seeds = {s: statistics.median(x) for (g, v, s), x in sorted(reps.items())
                    if (g, v) == (game, variant)}
        row = {"game": game, "variant": variant, "median_per_seed_by_seeds": by_seeds,
               "reps_by_seeds": {s: reps[(game, variant, s)] for s in by_seeds}}
        one, ten = reps.get((game, variant, 1)), reps.get((game, variant, 10))
        if one and ten:
            m1, m10 = by_seeds[1], by_seeds[10]
            row.update({
                "one_seed_reps": one, "ten_seeds_reps": ten,
                "one_seed_median": m1, "ten_seeds_median_per_seed": m10,
                "ten_seeds_aggregate": 10 * m10, "seeds_cost_ratio": m1 / m10,
                "seeds_cost_ratio_range": [min(one) / max(ten), max(one) / min(ten)],
            })
        rows.append(row)
    return rows


def _line(r: dict) -> str:
    medians = ", ".join(f"{s} seeds {m:.1f} ({len(r['reps_by_seeds'][s])} reps)"
                        for s, m in r["median_per_seed_by_seeds"].items())
    line = f"{r['game']:<10} {r['variant']:<7} steps/s per seed: {medians}"
    if "seeds_cost_ratio" in r:
        low, high = r["seeds_cost_ratio_range"]
        line += (f"; 10 seeds {r['ten_seeds_aggregate']:.1f} aggregate, 10-vs-1 cost "
                 f"{r['seeds_cost_ratio']:.2f} (reps {low:.2f}-{high:.2f})")
    return line


def main(keys: Keys, common: CommonKeys) -> int:
    files = str_list(keys.pool_files) or [common.out]
    if not all(Path(p).is_file() for p in files):
        raise ConfigError(f"pool: no file {files[0]} (run the train section first, or set "
                          "pool_files=)")
    rows = pool_rows(train_reps(files))
    for r in rows:
        print(_line(r))
    if not rows:
        print(f"pool: no train results in {', '.join(files)}")
    merge_json(common.out, "pool", {"command": command_line(), "files": files, "rows": rows})
    return 0
