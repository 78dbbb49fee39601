"""The Table 1 TicTacToe rows of one cell, from its two 256-game scorings (``run.sh``).

    python experiments/results/table1/tictactoe-resnet/table.py scalar > scalar-table.md

Reads ``eval256-<cell>-expert.json`` and ``eval256-<cell>-minimax.json`` beside this file (or,
for a cell trained as several programs of consecutive seeds, every
``eval256-<cell>-seeds<first>-<last>-<opponent>.json``, joined seed by seed) and prints a
Markdown table: the paper's muzero_reward ± std / opponent_reward; ours, MuZero moving
first (the mean ± std of the seed means / the opponent's mean); win / draw / loss rates
against the expert as first and as second player; draw / loss against perfect play (minimax
never loses, so its win column is always 0). Rates are seed means of 256 games per seed and
side.

    python experiments/results/table1/tictactoe-resnet/table.py onehot --differences

prints instead each variant's difference from MuZero (variant minus MuZero, in the mean over
seeds) in muzero_reward and in the loss rates, with a 95% percentile-bootstrap interval over
seeds (each variant's seeds resampled on their own, 10,000 resamples, numpy's generator with
seed 0: the same scorings give the same intervals).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))  # experiments/, for report.PAPER

from report import PAPER, PAPER_OPPONENT_REWARD  # noqa: E402


def rates(v: dict, outcomes: str, side: str) -> str:
    return " / ".join(f"{v[f'{o}_{side}']['mean']:.2f}" for o in outcomes.split())


def rows(expert: dict, minimax: dict) -> list[str]:
    lines = ["| variant | paper | ours, first | W / D / L first | W / D / L second | "
             "vs minimax: D / L first, D / L second |", "|---|---|---|---|---|---|"]
    for name, v in expert["variants"].items():
        paper = PAPER["tictactoe"].get(name)
        paper_text = "–" if paper is None else f"{paper[0]:.2f} ± {paper[1]:.2f}"
        if name in PAPER_OPPONENT_REWARD:
            paper_text += " / {:.2f} ± {:.2f}".format(*PAPER_OPPONENT_REWARD[name])
        ours = (f"{v['muzero_reward']['mean']:.2f} ± {v['muzero_reward']['std']:.2f} / "
                f"{v['opponent_reward']['mean']:.2f}")
        m = minimax["variants"][name]
        lines.append(f"| {name} | {paper_text} | {ours} | {rates(v, 'win draw loss', 'first')} | "
                     f"{rates(v, 'win draw loss', 'second')} | {rates(m, 'draw loss', 'first')}, "
                     f"{rates(m, 'draw loss', 'second')} |")
    return lines


def parts(cell: str, opponent: str) -> list[Path]:
    """The scoring files of ``cell`` against ``opponent``: the whole cell's, else its seed
    parts in seed order (``[]`` if neither is here)."""
    whole = HERE / f"eval256-{cell}-{opponent}.json"
    if whole.exists():
        return [whole]
    pattern = re.compile(rf"eval256-{re.escape(cell)}-seeds(\d+)-(\d+)-{opponent}\.json")
    found = [(m, p) for p in HERE.glob(f"eval256-{cell}-seeds*-{opponent}.json")
             if (m := pattern.fullmatch(p.name))]
    return [p for _, p in sorted(found, key=lambda mp: int(mp[0][1]))]


def check_seeds(path: Path, scoring: dict) -> None:
    """A part's file name ``...-seeds<first>-<last>-...`` must name the seeds it scored (the
    ``seeds`` list evaluate.py writes for every variant)."""
    m = re.search(r"-seeds(\d+)-(\d+)-", path.name)
    if m is None:
        return
    named = list(range(int(m[1]), int(m[2]) + 1))
    for name, figures in scoring["variants"].items():
        if figures["seeds"] != named:
            raise ValueError(f"{path.name} holds seeds {figures['seeds']} of {name}, "
                             f"not {m[1]}-{m[2]}")


def join(scorings: list[dict]) -> dict:
    """One scoring from parts over consecutive seeds: every figure's per-seed values joined,
    its mean and std (numpy's in float32, ddof 0, as evaluate.py's) over all of them, and the
    parts' seed lists joined (an error where two parts hold the same seed). One part is returned
    as it is."""
    if len(scorings) == 1:
        return scorings[0]
    names = [list(s["variants"]) for s in scorings]
    if any(n != names[0] for n in names):
        raise ValueError(f"the parts score different variants: {names}")
    for name in names[0]:
        seeds = [x for s in scorings for x in s["variants"][name]["seeds"]]
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"the parts hold the same seed twice ({name}: seeds {seeds})")
    variants = {}
    for name in names[0]:
        figures = {}
        for fig in scorings[0]["variants"][name]:
            if fig == "seeds":
                continue
            values = [x for s in scorings for x in s["variants"][name][fig]["per_seed"]]
            x = np.asarray(values, np.float32)  # evaluate.py's dtype: a 0.075 rounds alike
            figures[fig] = {"per_seed": values, "mean": float(x.mean()), "std": float(x.std())}
        figures["seeds"] = [x for s in scorings for x in s["variants"][name]["seeds"]]
        variants[name] = figures
    return {**scorings[0], "run_dir": [s["run_dir"] for s in scorings], "variants": variants}


DIFFERENCES = (("expert", "muzero_reward"), ("expert", "loss_first"), ("expert", "loss_second"),
               ("minimax", "loss_first"), ("minimax", "loss_second"))


def difference(a: list[float], b: list[float], resamples: int = 10_000,
               seed: int = 0) -> tuple[float, float, float]:
    """mean(a) - mean(b) and its 95% percentile-bootstrap interval, a and b resampled apart."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    rng = np.random.default_rng(seed)
    boot = (rng.choice(a, (resamples, a.size)).mean(1)
            - rng.choice(b, (resamples, b.size)).mean(1))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(a.mean() - b.mean()), float(lo), float(hi)


def difference_rows(expert: dict, minimax: dict, baseline: str = "muzero") -> list[str]:
    scorings = {"expert": expert, "minimax": minimax}
    head = " | ".join(f"{fig} ({opp})" for opp, fig in DIFFERENCES)
    lines = [f"| variant − {baseline} | {head} |", "|---|" + "---|" * len(DIFFERENCES)]
    for name in expert["variants"]:
        if name == baseline:
            continue
        cells = []
        for opp, fig in DIFFERENCES:
            v = scorings[opp]["variants"]
            d, lo, hi = difference(v[name][fig]["per_seed"], v[baseline][fig]["per_seed"])
            digits = 2 if fig == "muzero_reward" else 3
            cells.append(f"{d:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str]) -> int:
    differences = "--differences" in argv
    argv = [a for a in argv if a != "--differences"]
    if len(argv) != 1:
        print("usage: table.py CELL [--differences] (CELL: scalar or onehot)", file=sys.stderr)
        return 2
    cell, scorings = argv[0], []
    for opponent in ("expert", "minimax"):
        paths = parts(cell, opponent)
        if not paths:
            print(f"error: eval256-{cell}-{opponent}.json (or its seeds parts) is not here; "
                  "run.sh writes it", file=sys.stderr)
            return 1
        loaded = [json.loads(p.read_text()) for p in paths]
        for path, scoring in zip(paths, loaded, strict=True):
            if scoring.get("opponent") != opponent or scoring.get("eval_episodes") != 256:
                print(f"error: {path.name} is not a 256-game scoring against {opponent}",
                      file=sys.stderr)
                return 1
        try:
            for path, scoring in zip(paths, loaded, strict=True):
                check_seeds(path, scoring)
            scorings.append(join(loaded))
        except ValueError as e:
            print(f"error: {cell} against {opponent}: {e}", file=sys.stderr)
            return 1
    print("\n".join((difference_rows if differences else rows)(*scorings)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
