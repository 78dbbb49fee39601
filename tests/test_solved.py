"""Cartpole's "solved" over the last 100 test episodes (offzero.solved), with known answers."""

import numpy as np
import pytest

from offzero.solved import (
    last_counted_mean,
    last_episodes_mean,
    steps_until_solved_episodes,
    window_weights,
)


def _rows(returns_by_seed: dict) -> list[dict]:
    return [dict(seed=s, eval_index=i, train_step=100 * (i + 1), eval_return=float(r))
            for s, returns in returns_by_seed.items() for i, r in enumerate(returns)]


def test_window_weights():
    np.testing.assert_array_equal(window_weights(4), np.full(25, 4.0))  # Cartpole: 25 evals
    w = window_weights(3)  # 34 evaluations: 1 episode of the oldest one, then 33 x 3
    assert len(w) == 34 and w[0] == 1 and (w[1:] == 3).all() and w.sum() == 100
    np.testing.assert_array_equal(window_weights(256), [100.0])  # the last evaluation alone
    np.testing.assert_array_equal(window_weights(4, window=10), [2.0, 4.0, 4.0])
    with pytest.raises(ValueError):
        window_weights(0)


def test_last_episodes_mean_known_answers():
    got = last_episodes_mean([10, 20, 30, 40], episodes=4, window=10)
    np.testing.assert_array_equal(got[:2], [np.nan, np.nan])  # fewer than 10 episodes so far
    np.testing.assert_allclose(got[2:], [(2 * 10 + 4 * 20 + 4 * 30) / 10,
                                         (2 * 20 + 4 * 30 + 4 * 40) / 10])
    assert np.isnan(last_episodes_mean([500.0] * 24, episodes=4)).all()  # 96 episodes only


def test_equals_the_mean_of_the_last_100_episodes():
    """With 4 episodes per evaluation the weighted window is exactly the episode mean."""
    episodes = np.random.default_rng(0).uniform(0, 500, size=(40, 4))  # [evaluation, episode]
    got = last_episodes_mean(episodes.mean(1), episodes=4)
    flat = episodes.reshape(-1)
    want = [flat[max(0, 4 * (t + 1) - 100): 4 * (t + 1)].mean() if t >= 24 else np.nan
            for t in range(40)]
    np.testing.assert_allclose(got, want)


def test_steps_until_solved_over_100_episodes():
    # seed 0: 20 evaluations at 0, then 500: the last-25-evaluation mean is 500 (t - 19) / 25,
    # >= 195 first at t = 29 (step 3000; one evaluation's mean reached it at t = 20, step 2100),
    # >= 475 at t = 43, after the 40 evaluations. seed 1: 300 throughout: 195 is reached once
    # 100 episodes exist, at t = 24 (step 2500), never 475.
    rows = _rows({0: [0] * 20 + [500] * 20, 1: [300] * 40})
    got = steps_until_solved_episodes(rows, 195.0, episodes=4)
    assert got["per_seed"] == {"0": 3000, "1": 2500}
    # across seeds: (500 (t - 19) / 25 + 300) / 2 >= 195 first at t = 24 (mean (100 + 300) / 2)
    assert got["across_seeds"] == 2500
    assert steps_until_solved_episodes(rows, 475.0, episodes=4) == dict(
        per_seed={"0": None, "1": None}, across_seeds=None)


def test_summary_has_both_definitions():
    from offzero.config import Config, resolve
    from offzero.experiment import summarise

    cfg = resolve(Config(env="cartpole"))
    rows = [dict(r, variant="muzero") for r in _rows({0: [0] * 20 + [500] * 20})]
    out = summarise(cfg, rows)
    assert out["steps_until_solved"]["195"]["per_seed"] == {"0": 2100}  # one evaluation's mean
    assert out["steps_until_solved_100_episodes"]["195"] == dict(per_seed={"0": 3000},
                                                                across_seeds=3000)
    assert out["steps_until_solved_100_episodes"]["475"]["per_seed"] == {"0": None}


def test_counted_windows_match_the_fixed_ones_and_skip_empty_rows():
    """Counts of 4 each give last_episodes_mean's answers; a row of 0 games (an eval_lanes call
    that finished none, repeating the last figures) counts for nothing."""
    means = np.arange(30, dtype=float) * 7.0
    np.testing.assert_allclose(last_counted_mean(means, [4] * 30), last_episodes_mean(means, 4))
    got = last_counted_mean([10.0, 99.0, 20.0, 30.0], [6, 0, 3, 2], window=10)
    np.testing.assert_allclose(got, [np.nan, np.nan, np.nan, (5 * 10 + 3 * 20 + 2 * 30) / 10])
