"""The Table 1 TicTacToe rows of one cell, from its two 256-game scorings (``run.sh``).

    python experiments/results/table1/tictactoe-resnet/table.py scalar > scalar-table.md

Reads ``eval256-<cell>-expert.json`` and ``eval256-<cell>-minimax.json`` beside this file and
prints a Markdown table: the paper's muzero_reward ± std / opponent_reward; ours, MuZero moving
first (the mean ± std of the seed means / the opponent's mean); win / draw / loss rates
against the expert as first and as second player; draw / loss against perfect play (minimax
never loses, so its win column is always 0). Rates are seed means of 256 games per seed and
side.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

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


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: table.py CELL (scalar or onehot)", file=sys.stderr)
        return 2
    paths = [HERE / f"eval256-{argv[0]}-{opponent}.json" for opponent in ("expert", "minimax")]
    for path in paths:
        if not path.exists():
            print(f"error: {path.name} is not here; run.sh writes it", file=sys.stderr)
            return 1
    expert, minimax = (json.loads(p.read_text()) for p in paths)
    for scoring, opponent in ((expert, "expert"), (minimax, "minimax")):
        if scoring.get("opponent") != opponent or scoring.get("eval_episodes") != 256:
            print(f"error: eval256-{argv[0]}-{opponent}.json is not a 256-game scoring against "
                  f"{opponent}", file=sys.stderr)
            return 1
    print("\n".join(rows(expert, minimax)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
