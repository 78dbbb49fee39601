"""Cartpole's "solved" over the last 100 test episodes, from the per-evaluation means of
``metrics.csv`` (numpy only: ``experiments/report.py`` uses it without loading JAX).

gym's definition of solved is an average return of at least R over 100 consecutive episodes.
Each evaluation plays ``eval_episodes`` test episodes per seed and logs their mean, so the mean
of the last 100 episodes after evaluation ``t`` is the mean of the last ``ceil(100 / e)``
evaluation means weighted by their episode counts: exact when ``e`` divides 100 (Cartpole's
``e = 4``: the last 25 evaluations). Otherwise the oldest evaluation of the window counts for
only the episodes of it that fall among the last 100 (its mean stands for them), and when
``e >= 100`` it is the last evaluation's mean alone. Before 100 test episodes exist (the first
24 evaluations on Cartpole) there is no such mean, and a seed is not solved there.

With ``eval_lanes`` an evaluation's count is its own (the ``eval_games`` column: the test games
that finished during that call, 0 for a row that repeats the last figures), and the window
walks back over those counts the same way (:func:`last_counted_mean`).
"""

from __future__ import annotations

import math

import numpy as np

WINDOW_EPISODES = 100


def window_weights(episodes: int, window: int = WINDOW_EPISODES) -> np.ndarray:
    """Weights of the last ``ceil(window / episodes)`` evaluations, oldest first, summing to
    ``window``: ``episodes`` each, the oldest one's cut to what falls inside the window."""
    if episodes < 1 or window < 1:
        raise ValueError(f"episodes={episodes} and window={window} must be >= 1")
    count = max(1, math.ceil(window / episodes))
    weights = np.full(count, float(min(episodes, window)))
    weights[0] = window - (count - 1) * episodes if episodes < window else window
    return weights


def last_episodes_mean(eval_means, episodes: int, window: int = WINDOW_EPISODES) -> np.ndarray:
    """``[T]`` the mean return of the last ``window`` test episodes after each evaluation, from
    the evaluations' mean returns ``eval_means`` (``episodes`` games each); NaN while fewer than
    ``window`` episodes have been played."""
    x = np.asarray(eval_means, float)
    w = window_weights(episodes, window)
    out = np.full(len(x), np.nan)
    if len(x) >= len(w):
        # out[t] = sum_j w[j] * x[t - len(w) + 1 + j] / window for every complete window
        windows = np.lib.stride_tricks.sliding_window_view(x, len(w))
        out[len(w) - 1:] = windows @ w / w.sum()
    return out


def last_counted_mean(eval_means, counts, window: int = WINDOW_EPISODES) -> np.ndarray:
    """:func:`last_episodes_mean` when evaluation ``t`` stands for ``counts[t]`` episodes (any
    number, 0 included): after each evaluation, the mean of the last ``window`` episodes, the
    oldest evaluation in it counted for the episodes of it inside the window; NaN while fewer
    than ``window`` have been played."""
    x, c = np.asarray(eval_means, float), np.asarray(counts, float)
    out = np.full(len(x), np.nan)
    for t in range(len(x)):
        need, total = float(window), 0.0
        for j in range(t, -1, -1):
            take = min(c[j], need)
            if take > 0:
                total, need = total + take * x[j], need - take
            if need == 0:
                out[t] = total / window
                break
    return out


def first_step(steps, values, threshold: float) -> int | None:
    """The train step of the first entry of ``values`` that is >= ``threshold`` (NaN never is)."""
    hit = np.nonzero(np.nan_to_num(np.asarray(values, float), nan=-np.inf) >= threshold)[0]
    return int(np.asarray(steps)[hit[0]]) if len(hit) else None


def solved_over_episodes(series: list[list[dict]], threshold: float, episodes: int,
                         window: int = WINDOW_EPISODES) -> tuple[list[int | None], int | None]:
    """``(per_series, across)`` for runs ``series`` (each a list of ``metrics.csv`` rows with
    ``train_step`` and ``eval_return``, in eval order): the train step of the first evaluation
    after which the mean of the last ``window`` test episodes is >= ``threshold``, and the
    mean train step of the first evaluation index at which the mean over the series of that
    figure is (the last ``window`` episodes of every series together). ``None``: never."""
    means = [last_counted_mean([r["eval_return"] for r in e], [r["eval_games"] for r in e], window)
             if e and "eval_games" in e[0]  # an eval_lanes run: each row has its own count
             else last_episodes_mean([r["eval_return"] for r in e], episodes, window)
             for e in series]
    per = [first_step([r["train_step"] for r in e], m, threshold)
           for e, m in zip(series, means, strict=True)]
    if not series:
        return per, None
    n = min(len(e) for e in series)
    mean = np.mean([m[:n] for m in means], axis=0)
    steps = np.mean([[r["train_step"] for r in e[:n]] for e in series], axis=0)
    return per, first_step(steps, mean, threshold)


def steps_until_solved_episodes(rows: list[dict], threshold: float, episodes: int,
                                window: int = WINDOW_EPISODES) -> dict:
    """:func:`solved_over_episodes` of each seed of ``rows`` (``metrics.csv`` rows with
    ``seed``, ``train_step``, ``eval_return``, in eval order), as ``summary.json`` has it:
    ``per_seed`` (seed -> step or ``None``) and ``across_seeds``."""
    seeds = sorted({r["seed"] for r in rows})
    per, across = solved_over_episodes([[r for r in rows if r["seed"] == s] for s in seeds],
                                       threshold, episodes, window)
    return dict(per_seed={str(int(s)): p for s, p in zip(seeds, per, strict=True)},
                across_seeds=across)
