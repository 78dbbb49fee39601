#!/usr/bin/env bash
# Table 1's MiniGrid cells again, in one code version: 3x3 to 6x6, every Table 1 variant, 6
# seeds (36 entries per grid size, one compiled program each), the paper's settings; then one
# report over the four sizes, whose last column is the train step at which the seed mean first
# reaches 9.5 (the final return saturates at 10 for most variants, so it cannot rank them).
# Resumable: run it again to continue.
#   bash experiments/results/table1/minigrid/run.sh [RUNS_DIR]
set -euo pipefail
cd "$(dirname "$0")/../../../.."
runs=${1:-runs/table1-minigrid}
python experiments/sweep.py out="$runs" envs=minigrid ns=3,4,5,6 \
  variants=muzero,m0off,m0gb,m0offv,m0all,decay seeds=6
python experiments/report.py "$runs/minigrid-3" "$runs/minigrid-4" "$runs/minigrid-5" \
  "$runs/minigrid-6" --out experiments/results/table1/minigrid/rerun
