"""experiments/ttt_probe.py's move classification on hand-built boards (MuZero is X = +1)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np

spec = importlib.util.spec_from_file_location(
    "ttt_probe", Path(__file__).parents[1] / "experiments" / "ttt_probe.py")
ttt_probe = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = ttt_probe  # its keys are a dataclass, which looks its module up
spec.loader.exec_module(ttt_probe)

# X X . / O O . / . . .   X wins at 2 (a move to 5 blocks O's row, but misses the win).
WIN_AT_2 = [1, 1, 0, -1, -1, 0, 0, 0, 0]
# X . . / O O . / X . .   X has no win; O wins at 5 unless X blocks there.
BLOCK_AT_5 = [1, 0, 0, -1, -1, 0, 1, 0, 0]
# X X O / O . . / . . .   no threats; 6 lets O fork with 5 (rows 3-4-5 and column 2-5-8),
# while 4 is X's own fork (column 1-4-7 and diagonal 0-4-8).
FORK = [1, 1, -1, -1, 0, 0, 0, 0, 0]


def _classify(cases, movers=None, mask=None):
    boards = np.asarray([[b] for b, _ in cases], np.int8)
    actions = np.asarray([[a] for _, a in cases], np.int32)
    movers = np.zeros(actions.shape, np.int32) if movers is None else np.asarray(movers)
    mask = np.ones(actions.shape, bool) if mask is None else np.asarray(mask)
    return ttt_probe.classify(boards, actions, movers, mask)


def test_each_kind_of_move():
    counts = _classify([(WIN_AT_2, 5), (WIN_AT_2, 2), (BLOCK_AT_5, 8), (BLOCK_AT_5, 5),
                        (FORK, 6), (FORK, 4)])
    assert counts == dict(moves=6, missed_win=1, missed_block=1, other_blunder=1, lost_position=0)


def test_counts_only_muzeros_moves_of_running_games():
    counts = _classify([(BLOCK_AT_5, 8), (BLOCK_AT_5, 8), (FORK, 6)],
                       movers=[[1], [0], [0]], mask=[[True], [False], [True]])
    assert counts == dict(moves=1, missed_win=0, missed_block=0, other_blunder=1, lost_position=0)


def test_threat_positions():
    from offzero.envs.tictactoe import LINES

    boards, threat, triples = ttt_probe.threat_positions()
    assert len(boards) > 100 and boards.shape[1] == 9
    assert BLOCK_AT_5 in boards.tolist() and WIN_AT_2 not in boards.tolist()
    for board, cell in zip(boards, threat, strict=True):
        sums = board[LINES].sum(-1)
        assert (sums == -2).sum() == 1 and not (sums == 2).any() and board.sum() == 0
        assert board[cell] == 0 and cell in LINES[np.argmax(sums == -2)]
    i, a, b = triples.T
    assert (boards[i, a] == 0).all() and (boards[i, b] == 0).all() and (a != b).all()
    assert (a != threat[i]).all()  # X's move never blocks
    k = boards.tolist().index(BLOCK_AT_5)
    assert sorted(a[i == k].tolist()) == [1] * 4 + [2] * 4 + [7] * 4 + [8] * 4
