#!/usr/bin/env bash
# Gumbel MuZero against MuZero's pUCT search, with and without the greedy-path value target, at
# low simulation counts: MiniGrid 6x6 (2 and 5 simulations) and Cartpole (8 and 50), variants
# muzero, m0offv and decay, 6 seeds each, every other setting the paper's.
#   bash experiments/results/gumbel/run.sh [RUNS_DIR] [CARTPOLE_STEPS]
# Each sweep is one compiled program of 18 entries (3 variants x 6 seeds); a finished sweep is
# skipped and a killed one resumed when the script is run again.
set -euo pipefail
cd "$(dirname "$0")/../../.."
runs=${1:-runs/gumbel}
cartpole_steps=${2:-25000}
variants=muzero,m0offv,decay
for sims in 2 5; do
  for search in muzero gumbel; do
    python experiments/sweep.py out="$runs/minigrid-sims$sims-$search" envs=minigrid ns=6 \
      variants=$variants seeds=6 search=$search num_simulations=$sims
  done
done
for search in muzero gumbel; do
  python experiments/sweep.py out="$runs/cartpole-sims8-$search" envs=cartpole \
    variants=$variants seeds=6 search=$search num_simulations=8 steps="$cartpole_steps"
done
# At 50 simulations the serial test games dominate a Cartpole run on two cores (500-move games,
# 18 entries): 20 evaluation points (eval_every=500) instead of the default 50.
for search in muzero gumbel; do
  python experiments/sweep.py out="$runs/cartpole-sims50-$search" envs=cartpole \
    variants=$variants seeds=6 search=$search num_simulations=50 steps="$cartpole_steps" \
    eval_every=500
done
