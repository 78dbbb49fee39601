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
        variants[name] = {fig: (hi - lo if fig == "seeds" else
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
