"""Paper-style report of one or more runs: ``python experiments/report.py RUN_DIR... [--out DIR]``.

Reads ``metrics.csv`` and ``config.json`` of each run directory (a ``run.py`` run or a
``sweep.py`` cell), groups by (game, grid size, variant) and writes into ``DIR`` (default
``<first RUN_DIR>/report``): ``report.md`` (final return mean ± std over seeds beside the paper's
Table 1 and the difference, IQM with a bootstrap 95% CI over seeds, the mean test return over the
whole run, Cartpole steps until solved, the step where MiniGrid's seed mean first reaches 9.5)
and one figure per game/grid size (``curves-<game>.png`` and ``.svg``: the mean over seeds with a
min-max band per variant, as the paper's figures).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from offzero.config import Config

# The paper's Table 1: final reward mean ± spread; TicTacToe: (muzero, opponent) reward.
PAPER = {
    "cartpole": {"muzero": (306, 136), "m0off": (123, 74), "m0gb": (178, 92),
                 "m0offv": (250, 131), "m0all": (223, 93), "decay": (253, 121),
                 "decay_vp": (295, 143)},
    "tictactoe": {"muzero": (6.51, 4.95), "m0off": (1.22, 2.31), "m0gb": (2.54, 2.80),
                  "m0offv": (5.44, 4.52), "m0all": (3.89, 3.96), "decay": (7.23, 5.49)},
    "minigrid-3": {"muzero": (9.80, 0.18), "m0off": (1.51, 1.80), "m0gb": (9.67, 0.44),
                   "m0offv": (9.81, 0.17), "m0all": (9.45, 0.70), "decay": (9.74, 0.59)},
    "minigrid-4": {"muzero": (9.48, 0.61), "m0off": (1.23, 0.84), "m0gb": (5.81, 4.8),
                   "m0offv": (9.52, 1.25), "m0all": (7.67, 3.02), "decay": (9.64, 0.45)},
    "minigrid-5": {"muzero": (9.10, 0.80), "m0off": (0.75, 0.73), "m0gb": (1.36, 0.67),
                   "m0offv": (9.20, 1.20), "m0all": (7.78, 2.67), "decay": (9.39, 0.83)},
    "minigrid-6": {"muzero": (8.73, 1.20), "m0off": (0.26, 0.52), "m0gb": (0.44, 0.76),
                   "m0offv": (8.88, 1.33), "m0all": (7.40, 2.34), "decay": (9.18, 0.97)},
}
PAPER_STEPS_UNTIL_SOLVED = {"muzero": 4148, "m0offv": 3745, "m0all": 3348, "decay": 6648,
                            "decay_vp": 5848}


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (drops floor(n/4) from each end, as
    scipy.stats.trim_mean(x, 0.25) and rliable do)."""
    x = np.sort(np.asarray(x, float))
    cut = int(0.25 * len(x))
    return float(np.mean(x[cut: len(x) - cut]))


def bootstrap_ci(x: np.ndarray, stat=iqm, reps: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap 95% CI of ``stat`` over resampled seeds (fixed RNG: reproducible)."""
    x = np.asarray(x, float)
    rng = np.random.default_rng(seed)
    stats = [stat(x[rng.integers(0, len(x), len(x))]) for _ in range(reps)]
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return float(lo), float(hi)


# Config keys that differ between the runs of one table row by design (the row's variant and its
# seeds) or that do not change results; any other key that differs splits the row.
PER_RUN_KEYS = {"variant", "seeds", "seed", "alpha", "beta", "gamma", "delta", "offpolicy",
                "devices", "cpu_devices", "checkpoint_every"}


def load(run_dirs: list[Path]) -> dict:
    """(game key, variant, setting) -> {(run, seed): [rows in eval order]}.

    The game key is e.g. 'minigrid-6'. ``setting`` is "" unless runs of the same game differ in a
    config key outside ``PER_RUN_KEYS`` (e.g. ``offpolicy_clone``): then it names those keys'
    values (``"offpolicy_clone=after"``), so differently configured runs never share a row.
    """
    # A key missing from an older run's config.json takes its Config default (keys added later).
    defaults = {f.name: f.default for f in dataclasses.fields(Config)
                if f.default is not dataclasses.MISSING and not f.name.startswith("_")}
    configs = {d: {**defaults, **json.loads((d / "config.json").read_text())} for d in run_dirs}
    game_of = {d: c["env"] + (f"-{c['n']}" if c["env"] == "minigrid" else "")
               for d, c in configs.items()}
    setting = {}
    for d, cfg in configs.items():
        peers = [configs[e] for e in run_dirs if game_of[e] == game_of[d]]
        keys = sorted({k for c in peers for k in c} - PER_RUN_KEYS)
        varying = [k for k in keys if len({json.dumps(c.get(k)) for c in peers}) > 1]
        setting[d] = ", ".join(f"{k}={cfg.get(k)}" for k in varying)
    groups: dict = defaultdict(lambda: defaultdict(list))
    for d in run_dirs:
        with open(d / "metrics.csv", newline="") as fh:
            for r in csv.DictReader(fh):
                variant = r.get("variant") or configs[d]["variant"]
                groups[(game_of[d], variant, setting[d])][(str(d), int(r["seed"]))].append(
                    {k: (v if k == "variant" else float(v)) for k, v in r.items()})
    return groups


def label(variant: str, setting: str) -> str:
    return variant if not setting else f"{variant} [{setting}]"


def curves(seed_rows: dict, key: str = "eval_return"):
    """Mean, min and max over seeds per evaluation index, and the mean train step there."""
    n = min(len(v) for v in seed_rows.values())
    vals = np.array([[rows[i][key] for i in range(n)] for rows in seed_rows.values()])
    steps = np.array([[rows[i]["train_step"] for i in range(n)] for rows in seed_rows.values()])
    return steps.mean(0), vals.mean(0), vals.min(0), vals.max(0)


MINIGRID_REACH = 9.5  # MiniGrid's final returns saturate at 10: how soon a variant gets there


def first_step_at(steps: np.ndarray, mean: np.ndarray, threshold: float) -> int | None:
    """The mean train step of the first evaluation whose seed-mean return is >= ``threshold``."""
    hit = np.nonzero(mean >= threshold)[0]
    return int(steps[hit[0]]) if len(hit) else None


def summarise(groups: dict, paper_columns: bool = True) -> list[dict]:
    table = []
    for (game, variant, setting), seed_rows in sorted(groups.items()):
        finals = np.array([rows[-1]["eval_return"] for rows in seed_rows.values()])
        lo, hi = bootstrap_ci(finals)
        row = dict(game=game, variant=variant, setting=setting, seeds=len(finals),
                   mean=float(finals.mean()),
                   std=float(finals.std()), iqm=iqm(finals), ci=(lo, hi))
        paper = PAPER.get(game, {}).get(variant) if paper_columns else None
        row["paper"] = paper
        row["diff"] = None if paper is None else row["mean"] - paper[0]
        if game == "tictactoe":
            row["opponent"] = float(np.mean([r[-1]["opponent_reward"] for r in seed_rows.values()]))
        steps, mean, _, _ = curves(seed_rows)
        row["area"] = float(mean.mean())  # mean test return over the run: speed and level
        if game == "cartpole":
            row["solved"] = first_step_at(steps, mean, 195.0)
        if game.startswith("minigrid"):
            row["reach"] = first_step_at(steps, mean, MINIGRID_REACH)
        table.append(row)
    return table


def markdown(table: list[dict]) -> str:
    lines = ["| game | variant | seeds | final mean ± std | IQM [95% CI] | paper | ours − paper | "
             "mean over the run | extra |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        paper = "—" if r["paper"] is None else f"{r['paper'][0]} ± {r['paper'][1]}"
        diff = "—" if r["diff"] is None else f"{r['diff']:+.2f}"
        extra = ""
        if "opponent" in r:
            extra = f"opponent reward {r['opponent']:.2f}"
        if "solved" in r:
            extra = (f"steps until solved (195): {r['solved']} "
                     f"(paper {PAPER_STEPS_UNTIL_SOLVED.get(r['variant'], 'not solved')})")
        if "reach" in r:
            extra = f"seed mean >= {MINIGRID_REACH} at step {r['reach'] or 'never'}"
        lines.append(
            f"| {r['game']} | {label(r['variant'], r['setting'])} | {r['seeds']} | "
            f"{r['mean']:.2f} ± {r['std']:.2f} | "
            f"{r['iqm']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}] | {paper} | {diff} | "
            f"{r['area']:.2f} | {extra} |")
    return "\n".join(lines) + "\n"


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` evaluation points (1: unchanged)."""
    x = np.asarray(x, float)
    if window <= 1:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - window, 0)
    return (c[i] - c[lo]) / (i - lo)


def mean_ci(vals: np.ndarray, reps: int = 1000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile-bootstrap 95% CI of the mean over seeds at each evaluation (``vals [S, T]``)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, vals.shape[0], (reps, vals.shape[0]))
    means = vals[idx].mean(axis=1)  # [reps, T]
    return np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def figures(groups: dict, out: Path, band: str = "minmax", window: int = 1) -> list[Path]:
    """One figure per game; one panel per setting (e.g. ``search=gumbel``) when runs differ in
    one. ``band``: "minmax" over seeds (the paper's figures) or "ci" (95% bootstrap CI of the
    mean); ``window``: moving average over evaluation points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for game in sorted({g for g, _, _ in groups}):
        settings = sorted({st for g, _, st in groups if g == game})
        fig, axes = plt.subplots(1, len(settings), figsize=(5 * len(settings) + 1, 4),
                                 sharey=True, squeeze=False)
        for ax, setting in zip(axes[0], settings, strict=True):
            for (g, variant, st), seed_rows in sorted(groups.items()):
                if g != game or st != setting:
                    continue
                n = min(len(v) for v in seed_rows.values())
                vals = np.array([[rows[i]["eval_return"] for i in range(n)]
                                 for rows in seed_rows.values()])
                steps = np.array([[rows[i]["train_step"] for i in range(n)]
                                  for rows in seed_rows.values()]).mean(0)
                lo, hi = mean_ci(vals) if band == "ci" else (vals.min(0), vals.max(0))
                ax.plot(steps, smooth(vals.mean(0), window), label=variant)
                ax.fill_between(steps, smooth(lo, window), smooth(hi, window), alpha=0.2)
            ax.set_xlabel("training step")
            ax.set_title(f"{game} {setting}".strip())
            ax.legend(fontsize=8)
        what = "95% bootstrap CI of the mean" if band == "ci" else "min-max band over seeds"
        axes[0][0].set_ylabel(f"test return (mean, {what})")
        fig.tight_layout()
        for ext in ("png", "svg"):
            path = out / f"curves-{game}.{ext}"
            fig.savefig(path, dpi=120)
            written.append(path)
        plt.close(fig)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--band", choices=("minmax", "ci"), default="minmax",
                        help="curves' band: min-max over seeds (the paper's) or 95%% CI of the mean")
    parser.add_argument("--smooth", type=int, default=1,
                        help="moving average over this many evaluation points")
    parser.add_argument("--no-paper", action="store_true",
                        help="leave out the paper's Table 1 columns (runs not at its settings)")
    args = parser.parse_args(argv)
    missing = [d for d in args.runs if not (d / "metrics.csv").exists()]
    if missing:
        parser.error(f"no metrics.csv in {missing[0]}")
    out = args.out or args.runs[0] / "report"
    out.mkdir(parents=True, exist_ok=True)
    groups = load(args.runs)
    table = summarise(groups, paper_columns=not args.no_paper)
    (out / "report.md").write_text("# offzero report\n\n" + markdown(table))
    figures(groups, out, band=args.band, window=args.smooth)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
