"""The TicTacToe residual-net table (experiments/results/table1/tictactoe-resnet/table.py): a cell
scored in seed parts gives the same rows as the same seeds scored at once."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).parents[1]
HERE = ROOT / "experiments" / "results" / "table1" / "tictactoe-resnet"


def load_table():
    spec = importlib.util.spec_from_file_location("ttt_resnet_table", HERE / "table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def split(scoring: dict, lo: int, hi: int) -> dict:
    """The seeds lo..hi-1 of a committed scoring, as evaluate.py writes a part."""
    variants = {}
    for name, figures in scoring["variants"].items():
        variants[name] = {fig: (v[lo:hi] if fig == "seeds" else
                                {"per_seed": v["per_seed"][lo:hi], "mean": 0.0, "std": 0.0})
                          for fig, v in figures.items()}
    return {**scoring, "variants": variants}


def test_seed_parts_join_to_the_whole_cell(tmp_path, monkeypatch, capsys):
    table = load_table()
    assert table.main(["scalar"]) == 0
    whole = capsys.readouterr().out
    assert whole.strip() == (HERE / "scalar-table.md").read_text().strip()
    for opponent in ("expert", "minimax"):
        scoring = json.loads((HERE / f"eval256-scalar-{opponent}.json").read_text())
        for lo, hi in ((0, 2), (2, 5), (5, 10)):
            part = split(scoring, lo, hi)
            path = tmp_path / f"eval256-scalar-seeds{lo}-{hi - 1}-{opponent}.json"
            path.write_text(json.dumps(part))
    monkeypatch.setattr(table, "HERE", tmp_path)
    assert table.main(["scalar"]) == 0
    assert capsys.readouterr().out == whole


def test_a_missing_scoring_is_one_clear_error(tmp_path, monkeypatch, capsys):
    table = load_table()
    monkeypatch.setattr(table, "HERE", tmp_path)
    assert table.main(["onehot"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: eval256-onehot-expert.json") and err.count("\n") == 1


def write_parts(tmp_path, ranges, names=None):
    """The committed scalar scorings, split into parts of ``ranges`` under file names
    ``names`` (default: the ranges' own)."""
    for opponent in ("expert", "minimax"):
        scoring = json.loads((HERE / f"eval256-scalar-{opponent}.json").read_text())
        for i, (lo, hi) in enumerate(ranges):
            first, last = names[i] if names else (lo, hi - 1)
            path = tmp_path / f"eval256-scalar-seeds{first}-{last}-{opponent}.json"
            path.write_text(json.dumps(split(scoring, lo, hi)))


def test_parts_that_share_a_seed_are_one_clear_error(tmp_path, monkeypatch, capsys):
    table = load_table()
    monkeypatch.setattr(table, "HERE", tmp_path)
    write_parts(tmp_path, ((0, 5), (4, 10)))
    assert table.main(["scalar"]) == 1
    err = capsys.readouterr().err
    assert "the same seed twice" in err and err.count("\n") == 1


def test_a_part_whose_name_misstates_its_seeds_is_one_clear_error(tmp_path, monkeypatch, capsys):
    table = load_table()
    monkeypatch.setattr(table, "HERE", tmp_path)
    write_parts(tmp_path, ((0, 5), (5, 10)), names=((0, 4), (6, 10)))
    assert table.main(["scalar"]) == 1
    err = capsys.readouterr().err
    assert "eval256-scalar-seeds6-10-expert.json holds seeds [5, 6, 7, 8, 9]" in err
    assert err.count("\n") == 1


def test_differences_from_muzero(capsys):
    """Each variant minus MuZero, with a bootstrap interval that holds the difference."""
    table = load_table()
    assert table.main(["scalar", "--differences"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| variant − muzero | muzero_reward (expert) |")
    assert [line.split(" | ")[0] for line in lines[2:]] == [
        "| m0off", "| m0gb", "| m0offv", "| m0all", "| decay"]
    expert = json.loads((HERE / "eval256-scalar-expert.json").read_text())["variants"]
    d = expert["m0off"]["muzero_reward"]["mean"] - expert["muzero"]["muzero_reward"]["mean"]
    first = lines[2].split(" | ")[1]
    assert first.startswith(f"{d:+.2f} [")
    lo, hi = (float(x) for x in first[first.index("[") + 1:-1].split(", "))
    assert lo <= d <= hi and lo < hi
    assert table.difference([1.0, 1.0], [0.0, 0.0]) == (1.0, 1.0, 1.0)
