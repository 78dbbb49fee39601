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


def join(scorings: list[dict]) -> dict:
    """One scoring from parts over consecutive seeds: every figure's per-seed values joined,
    its mean and std (numpy's in float32, ddof 0, as evaluate.py's) over all of them. One part is
    returned as it is."""
    if len(scorings) == 1:
        return scorings[0]
    names = [list(s["variants"]) for s in scorings]
    if any(n != names[0] for n in names):
        raise ValueError(f"the parts score different variants: {names}")
    variants = {}
    for name in names[0]:
        figures = {}
        for fig in scorings[0]["variants"][name]:
            if fig == "seeds":
                continue
            values = [x for s in scorings for x in s["variants"][name][fig]["per_seed"]]
            x = np.asarray(values, np.float32)  # evaluate.py's dtype: a 0.075 rounds alike
            figures[fig] = {"per_seed": values, "mean": float(x.mean()), "std": float(x.std())}
        figures["seeds"] = sum(s["variants"][name]["seeds"] for s in scorings)
        variants[name] = figures
    return {**scorings[0], "run_dir": [s["run_dir"] for s in scorings], "variants": variants}


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: table.py CELL (scalar or onehot)", file=sys.stderr)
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
            scorings.append(join(loaded))
        except ValueError as e:
            print(f"error: {cell} against {opponent}: {e}", file=sys.stderr)
            return 1
    print("\n".join(rows(*scorings)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
