"""offzero's envs against the libraries' own (experiments/parity.py): TicTacToe vs pgx's
tic_tac_toe, Cartpole vs gymnax's CartPole-v1, MiniGrid vs navix's Empty rooms."""

import importlib.util
from pathlib import Path

import pytest

_FOUND = importlib.util.spec_from_file_location(
    "parity", Path(__file__).parents[1] / "experiments" / "parity.py")
parity = importlib.util.module_from_spec(_FOUND)
_FOUND.loader.exec_module(parity)


def _need(lib):
    pytest.importorskip(lib, reason=f'the {lib} extra is not installed (pip install -e ".[{lib}]")')


def test_tictactoe_matches_pgx_over_1000_random_games():
    _need("pgx")
    out = parity.ttt_vs_pgx(1000)
    assert out["x_wins"] + out["o_wins"] + out["draws"] == 1000
    assert out["draws"] > 0 and out["o_wins"] > 0 and out["length_min"] == 5


def test_cartpole_matches_gymnax_from_the_same_states():
    _need("gymnax")
    out = parity.cartpole_vs_gymnax(200)
    assert out["truncated_at_500"] > 0 and out["length_min"] < 50  # both ends were compared
    assert out["max_obs_abs_diff"] < 1e-4


def test_minigrid_matches_navix_where_they_meet():
    _need("navix")
    three, four = parity.minigrid_vs_navix(200, sizes=(3, 4))
    assert three["sequences"] == 64 and three["reached_goal"] == 50  # >= 2 downs and >= 2 rights
    assert 0 < four["reached_goal"] < four["sequences"]


def test_parity_script_answers_bad_arguments_in_one_line(capsys, monkeypatch):
    assert parity.main(["ttt", "--games", "0"]) == 2
    assert "--games=0" in capsys.readouterr().err
    import offzero.envs.adapters as adapters

    monkeypatch.setattr(adapters, "installed", lambda lib: lib != "navix")
    assert parity.main(["minigrid"]) == 2
    assert 'pip install -e ".[navix]"' in capsys.readouterr().err
