#!/bin/bash
# MiniGrid 6x6, muzero / m0off / m0gb, 6 seeds, self-play acting with stale parameters
# (`actor_lag`, README.md). Run from the repository root; each sweep is one program of 18 entries.
set -e
for L in 11 19 0 101; do
    nice -n 5 python experiments/sweep.py out=runs/stale-lag$L envs=minigrid ns=6 \
        variants=muzero,m0off,m0gb seeds=6 actor_lag=$L
done
CELLS="runs/stale-lag0/minigrid-6 runs/stale-lag11/minigrid-6 runs/stale-lag19/minigrid-6 runs/stale-lag101/minigrid-6"
# report.md and curves-minigrid-6.png: the paper's columns, min-max bands
python experiments/report.py $CELLS --out experiments/results/staleness
# ci/: 95% CI bands, 5-point moving average, no paper columns
python experiments/report.py $CELLS --out experiments/results/staleness/ci --no-paper --band ci --smooth 5
for L in 0 11 19 101; do
    cp runs/stale-lag$L/minigrid-6/summary.json experiments/results/staleness/summary-lag$L.json
done
# compare.txt: each lag's mean return over the run against lag 0's, bootstrap CI over seeds
python experiments/results/staleness/compare.py runs > experiments/results/staleness/compare.txt
