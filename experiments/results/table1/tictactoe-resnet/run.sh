#!/usr/bin/env bash
# Table 1's TicTacToe cell on the network at the paper's MuZero level, and again with the one-hot
# action plane: every Table 1 variant x 10 seeds x 25k steps (the preset's training values), one
# compiled program of 60 entries per cell, test games against the expert with MuZero moving
# first and (eval_second) second. The network and search are muzero-general's TicTacToe setup
# (docs/results.md, "TicTacToe: the network study"): its residual network with BatchNorm,
# tree-wide min-max Q and its first root visits. Then each final checkpoint is scored again
# against the expert and against perfect play (minimax), 256 games per seed and side, and
# table.py turns those scorings into the rows of docs/results.md (<cell>-table.md).
# Resumable: run it again to continue. Keys after RUNS_DIR go to both sweeps, e.g.
# checkpoint_every=1000 to save more often on a resume.
#   bash experiments/results/table1/tictactoe-resnet/run.sh [RUNS_DIR] [key=value ...]
set -euo pipefail
cd "$(dirname "$0")/../../../.."
runs=${1:-runs/ttt-table1}
here=experiments/results/table1/tictactoe-resnet
variants=muzero,m0off,m0gb,m0offv,m0all,decay
net="network=resnet resnet_batch_norm=true qtransform=tree_minmax root_selection=muzero_general"
for cell in scalar onehot; do
  python experiments/sweep.py out="$runs/$cell" envs=tictactoe variants=$variants seeds=10 \
    $net resnet_action_plane=$cell eval_second=true "${@:2}"
done
for cell in scalar onehot; do
  for opp in expert minimax; do
    [ -e "$here/eval256-$cell-$opp.json" ] || python experiments/evaluate.py \
      "$runs/$cell/tictactoe-0" eval_episodes=256 eval_second=true opponent=$opp \
      out="$here/eval256-$cell-$opp.json"
  done
done
for cell in scalar onehot; do
  python experiments/report.py "$runs/$cell/tictactoe-0" --out "$here/$cell"
  python "$here/table.py" $cell > "$here/$cell-table.md"  # the rows of docs/results.md
done
