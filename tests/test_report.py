"""experiments/report.py on a small synthetic set of metrics with known answers."""

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np

spec = importlib.util.spec_from_file_location(
    "report", Path(__file__).parents[1] / "experiments" / "report.py")
report = importlib.util.module_from_spec(spec)
spec.loader.exec_module(report)


SIDES = [f"{k}_{side}" for side in ("first", "second") for k in ("win", "draw", "loss")]


def _write_run(d: Path, env: str, variant: str, curves_by_seed: dict, n=None, sides=None,
               **config):
    """A run directory; ``sides``: seed -> the six final ``win_first .. loss_second`` rates."""
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps(dict(env=env, n=n, variant=variant, **config)))
    with open(d / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["variant", "seed", "eval_index", "train_step",
                                           "eval_return", "opponent_reward"]
                           + (SIDES if sides else []))
        w.writeheader()
        for seed, returns in curves_by_seed.items():
            for i, r in enumerate(returns):
                w.writerow(dict(variant=variant, seed=seed, eval_index=i, train_step=100 * (i + 1),
                                eval_return=r, opponent_reward=0.0,
                                **(dict(zip(SIDES, sides[seed], strict=True)) if sides else {})))


def test_iqm_and_bootstrap_known_answers():
    assert report.iqm(np.arange(1, 9)) == 4.5  # mean of 3, 4, 5, 6
    assert report.iqm([1.0, 2.0, 3.0]) == 2.0  # n < 4: nothing trimmed
    lo, hi = report.bootstrap_ci(np.full(6, 7.0))
    assert lo == hi == 7.0
    lo, hi = report.bootstrap_ci(np.arange(10.0))
    assert lo < report.iqm(np.arange(10.0)) < hi


def test_bootstrap_is_rliables_and_reproducible():
    """The intervals are rliable's stratified bootstrap; rliable draws from numpy's global RNG
    (its random_state is not used by its sampler), which report.seeded fixes and restores."""
    from rliable import library, metrics

    x = np.random.default_rng(1).normal(size=10)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    ci = report.bootstrap_ci(x)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # the caller's RNG is kept
    assert report.bootstrap_ci(x) == ci
    np.random.seed(report.BOOTSTRAP_SEED)
    _, want = library.get_interval_estimates(
        {"x": x[:, None]}, lambda s: np.array([metrics.aggregate_iqm(s)]),
        reps=report.BOOTSTRAP_REPS)
    np.testing.assert_allclose(ci, want["x"][:, 0])
    assert report.bootstrap_ci(x, seed=1) != ci


def test_profile_function_is_rliables_score_distribution():
    from rliable import library

    scores = {"a": np.random.default_rng(2).uniform(size=(7, 1)), "b": np.full((3, 1), 0.5)}
    with report.seeded():
        ours = library.create_performance_profile(
            scores, report.PROFILE_TAUS, custom_profile_func=report.score_distribution, reps=200)
    with report.seeded():
        default = library.create_performance_profile(scores, report.PROFILE_TAUS, reps=200)
    for got, want in zip(ours, default, strict=True):
        for k in scores:
            np.testing.assert_allclose(got[k], want[k])
    # b: every seed at 0.5 -> the fraction above tau is 1 below 0.5 and 0 from 0.5 on
    np.testing.assert_array_equal(ours[0]["b"], (report.PROFILE_TAUS < 0.5).astype(float))
    # the normalisation: a paper game's return range, else that of the final returns reported
    assert report.return_range("minigrid-4", {}) == (0.0, 10.0)
    assert report.return_range("pgx:connect_four", {"a": [1.0, -1.0], "b": [0.0]}) == (-1.0, 1.0)
    assert report.return_range("navix:x", {"a": [3.0, 3.0]}) == (3.0, 4.0)


def test_report_table_and_figures(tmp_path):
    _write_run(tmp_path / "a", "cartpole", "muzero",
               {0: [100, 200, 300], 1: [50, 190, 250]})
    _write_run(tmp_path / "b", "minigrid", "decay", {0: [0, 10, 10], 1: [0, 0, 8]}, n=6)
    assert report.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = tmp_path / "a" / "report"
    text = (out / "report.md").read_text()
    # cartpole muzero: finals 300, 250 -> mean 275 ± 25; paper 306 -> -31.00
    assert "| cartpole | muzero | 2 | 275.00 ± 25.00 |" in text and "| -31.00 |" in text
    # mean curve 75, 195, 275 -> solved (>= 195) at the 2nd evaluation, step 200
    assert "steps until solved (195): 200 (paper 4148)" in text
    # minigrid-6 decay: finals 10, 8 -> 9.00 ± 1.00 vs the paper's 9.18
    assert "| minigrid-6 | decay | 2 | 9.00 ± 1.00 |" in text and "| -0.18 |" in text
    for name in ("curves-cartpole.png", "curves-cartpole.svg", "curves-minigrid-6.png",
                 "profile-cartpole.png", "profile-cartpole.svg", "profile-minigrid-6.svg"):
        assert (out / name).stat().st_size > 1000
    assert "normalised as cartpole: r / 500; minigrid-6: r / 10" in text
    # the same runs give the same report (every bootstrap starts from BOOTSTRAP_SEED)
    again = tmp_path / "again"
    assert report.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(again)]) == 0
    assert (again / "report.md").read_text() == text
    for name in ("curves-cartpole.svg", "profile-minigrid-6.svg", "curves-minigrid-6.png"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_band_smoothing_and_no_paper_options(tmp_path):
    _write_run(tmp_path / "a", "tictactoe", "decay", {0: [0, 10, 20, 20], 1: [0, 0, 10, 20]})
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "a"), "--out", str(out), "--band", "ci", "--smooth", "2",
                        "--no-paper"]) == 0
    text = (out / "report.md").read_text()
    assert "| tictactoe | decay | 2 | 20.00 ± 0.00 |" in text and "| — | — |" in text
    assert "tictactoe: r / 20" in text
    for name in ("curves-tictactoe.svg", "profile-tictactoe.png"):
        assert (out / name).stat().st_size > 1000


def test_cartpole_solved_over_the_last_100_episodes(tmp_path):
    """4 test episodes per evaluation (the preset): 25 evaluations make 100 episodes. Seed 0:
    20 evaluations at 0, then 500; seed 1: 300 throughout. The seeds' mean of the last 100
    episodes is first >= 195 at the 25th evaluation, (100 + 300) / 2 = 200, step 2500; 475 is
    never reached. One evaluation's seed mean got to 250 at the 21st (step 2100)."""
    _write_run(tmp_path / "a", "cartpole", "muzero", {0: [0] * 20 + [500] * 10, 1: [300] * 30})
    (row,) = report.summarise(report.load([tmp_path / "a"]))
    assert row["solved"] == 2100
    assert row["solved_episodes"] == {195: (2500, 2), 475: (None, 0)}
    assert ("mean of the last 100 test episodes >= 195: step 2500 (2/2 seeds), >= 475: never "
            "(0/2 seeds)") in report.markdown([row])


def test_differently_configured_runs_get_separate_rows(tmp_path):
    """Runs of one game and variant that differ in a setting are never averaged together."""
    common = dict(seeds=2, offpolicy_clone="before")
    _write_run(tmp_path / "a", "minigrid", "m0off", {0: [0, 10], 1: [0, 6]}, n=3, **common)
    _write_run(tmp_path / "b", "minigrid", "m0off", {0: [0, 0], 1: [0, 2]}, n=3,
               **dict(common, offpolicy_clone="after"))
    _write_run(tmp_path / "c", "minigrid", "muzero", {0: [5, 10]}, n=3, seeds=1,
               tensorboard=True)  # seeds and logging differ by design: no split; a missing
    # key takes its default
    assert report.main([str(tmp_path / d) for d in "abc"]) == 0
    text = (tmp_path / "a" / "report" / "report.md").read_text()
    assert "| minigrid-3 | m0off [offpolicy_clone=before] | 2 | 8.00 ± 2.00 |" in text
    assert "| minigrid-3 | m0off [offpolicy_clone=after] | 2 | 1.00 ± 1.00 |" in text
    assert "| minigrid-3 | muzero [offpolicy_clone=before] | 1 | 10.00 ± 0.00 |" in text


def test_minigrid_reach_and_mean_over_the_run(tmp_path):
    """Seed means 5, 9.5, 10 at steps 100, 200, 300: 9.5 is first reached at step 200 and the
    mean over the run is 8.17; a variant that never gets there says so."""
    _write_run(tmp_path / "m", "minigrid", "muzero", {0: [0, 9, 10], 1: [10, 10, 10]}, n=6)
    _write_run(tmp_path / "o", "minigrid", "m0offv", {0: [0, 0, 5], 1: [0, 9, 9]}, n=6)
    table = {r["variant"]: r for r in report.summarise(report.load([tmp_path / "m",
                                                                    tmp_path / "o"]))}
    assert table["muzero"]["reach"] == 200
    np.testing.assert_allclose(table["muzero"]["area"], (5 + 9.5 + 10) / 3)
    assert table["m0offv"]["reach"] is None
    assert "at step never" in report.markdown([table["m0offv"]])
    assert all(r["paper"] is None for r in report.summarise(
        report.load([tmp_path / "m"]), paper_columns=False))


def test_smoothing_and_mean_ci_known_answers():
    np.testing.assert_allclose(report.smooth(np.array([0.0, 2.0, 4.0, 6.0]), 2), [0, 1, 3, 5])
    np.testing.assert_array_equal(report.smooth(np.array([1.0, 5.0]), 1), [1, 5])
    lo, hi = report.mean_ci(np.full((6, 3), 4.0))
    np.testing.assert_array_equal(lo, 4.0)
    np.testing.assert_array_equal(hi, 4.0)
    vals = np.random.default_rng(0).normal(size=(8, 2))
    lo, hi = report.mean_ci(vals)
    assert (lo < vals.mean(0)).all() and (vals.mean(0) < hi).all()


def test_tictactoe_wins_draws_and_losses_per_side(tmp_path):
    """With eval_second the TicTacToe row gives the final W/D/L, mean over seeds, per side."""
    sides = {0: [0.5, 0.25, 0.25, 0.0, 0.5, 0.5], 1: [1.0, 0.0, 0.0, 0.5, 0.0, 0.5]}
    _write_run(tmp_path / "a", "tictactoe", "muzero", {0: [0, 10], 1: [0, 20]}, sides=sides)
    _write_run(tmp_path / "b", "tictactoe", "decay", {0: [0, 10], 1: [0, 20]})
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    muzero = next(line for line in text.splitlines() if "| muzero |" in line)
    assert "W/D/L moving first 0.75 / 0.12 / 0.12; W/D/L moving second 0.25 / 0.25 / 0.50" in muzero
    decay = next(line for line in text.splitlines() if "| decay |" in line)
    assert "W/D/L" not in decay and "opponent reward 0.00" in decay


def test_every_two_player_game_gets_the_per_side_rates(tmp_path):
    """Any game whose test games have an opponent (a pgx game here), not only TicTacToe."""
    sides = {0: [0.5, 0.25, 0.25, 0.0, 0.5, 0.5], 1: [1.0, 0.0, 0.0, 0.5, 0.0, 0.5]}
    _write_run(tmp_path / "a", "pgx:connect_four", "muzero", {0: [0, 1], 1: [0, 0]}, sides=sides)
    out = tmp_path / "out"
    assert report.main([str(tmp_path / "a"), "--out", str(out)]) == 0
    row = next(line for line in (out / "report.md").read_text().splitlines()
               if "| muzero |" in line)
    assert "| pgx:connect_four |" in row
    assert "W/D/L moving first 0.75 / 0.12 / 0.12; W/D/L moving second 0.25 / 0.25 / 0.50" in row
    assert (out / "curves-pgx-connect_four.png").exists()  # no ':' in file names
