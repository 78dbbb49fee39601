"""Each lag's mean test return over the run against lag 0's, per variant, with a bootstrap 95% CI
of the difference over seeds: ``python experiments/results/staleness/compare.py RUNS_ROOT``
(the ``runs/`` that holds ``stale-lag<L>/minigrid-6``)."""

import csv
import sys
from pathlib import Path

import numpy as np

LAGS = (11, 19, 101)


def run_means(cell: Path, variant: str) -> np.ndarray:
    """Per seed, the mean of ``eval_return`` over every evaluation of the run."""
    with open(cell / "metrics.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["variant"] == variant]
    seeds = sorted({int(r["seed"]) for r in rows})
    return np.array([np.mean([float(r["eval_return"]) for r in rows if int(r["seed"]) == s])
                     for s in seeds])


def main(root: Path) -> None:
    rng = np.random.default_rng(0)
    for variant in ("muzero", "m0off", "m0gb"):
        base = run_means(root / "stale-lag0" / "minigrid-6", variant)
        for lag in LAGS:
            a = run_means(root / f"stale-lag{lag}" / "minigrid-6", variant)
            boot = [rng.choice(a, len(a)).mean() - rng.choice(base, len(base)).mean()
                    for _ in range(4000)]
            lo, hi = np.percentile(boot, [2.5, 97.5])
            print(f"{variant:7s} lag {lag:3d}: {a.mean():.2f} against lag 0's {base.mean():.2f}, "
                  f"{a.mean() - base.mean():+.2f} [95% CI {lo:+.2f}, {hi:+.2f}]; per seed "
                  + " ".join(f"{x:.2f}" for x in a))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
