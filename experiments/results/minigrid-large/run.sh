#!/usr/bin/env bash
# MiniGrid past the paper's sizes: 8x8 and 10x10, every Table 1 variant, 6 seeds, one compiled
# program per size (36 entries). Every setting is the paper's 5x5/6x6 one (5 simulations, K = 7,
# n = 7, discount 0.978, buffer 5000 games, batch 32) except the training steps, scaled with the
# side length so each seed plays about as many games as at 6x6: an episode is 2N moves, so
# 20,000 x N / 6 train steps (27,000 for 8x8, 33,000 for 10x10; the decay's boundaries are the
# paper's 5,000 and 10,000 as for every MiniGrid size). Resumable: run it again to continue.
#   bash experiments/results/minigrid-large/run.sh [RUNS_DIR]
set -euo pipefail
cd "$(dirname "$0")/../../.."
runs=${1:-runs/minigrid-large}
variants=muzero,m0off,m0gb,m0offv,m0all,decay
python experiments/sweep.py out="$runs/n8" envs=minigrid ns=8 variants=$variants seeds=6 steps=27000
python experiments/sweep.py out="$runs/n10" envs=minigrid ns=10 variants=$variants seeds=6 steps=33000
python experiments/report.py "$runs/n8/minigrid-8" "$runs/n10/minigrid-10" --no-paper \
  --out experiments/results/minigrid-large
