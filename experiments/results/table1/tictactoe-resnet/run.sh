#!/usr/bin/env bash
# Table 1's TicTacToe cell on the network at the paper's MuZero level, and again with the one-hot
# action plane: every Table 1 variant x 10 seeds x 25k steps (the preset's training values), one
# compiled program of 60 entries per cell, test games against the expert with MuZero moving
# first and (eval_second) second. The network and search are muzero-general's TicTacToe setup
# (docs/results.md, "TicTacToe: the network study"): its residual network with BatchNorm,
# tree-wide min-max Q and its first root visits. Then each final checkpoint is scored again
# against the expert and against perfect play (minimax), 256 games per seed and side, and
# table.py turns those scorings into the rows of docs/results.md (<cell>-table.md).
# The onehot cell trains as two programs of 30 entries, seeds 0-4 and 5-9 (seed i uses
# PRNGKey(seed + i), the keys of one 10-seed program), 2-2.5 h each on two cores, so that
# each part fits in one sitting; the scorings, the report and the table join the parts.
# Resumable: run it again to continue. Keys after RUNS_DIR go to every sweep, e.g.
# checkpoint_every=1000 to save more often on a resume. PARTS="onehot-seeds5-9" (names from
# `all` below, space-separated) trains and scores only those parts, then remakes the reports
# and tables from what is here: the other parts' committed scorings and records.
#   [PARTS="..."] bash experiments/results/table1/tictactoe-resnet/run.sh [RUNS_DIR] [key=value ...]
set -euo pipefail
cd "$(dirname "$0")/../../../.."
runs=${1:-runs/ttt-table1}
here=experiments/results/table1/tictactoe-resnet
variants=muzero,m0off,m0gb,m0offv,m0all,decay
net="network=resnet resnet_batch_norm=true qtransform=tree_minmax root_selection=muzero_general"
# part:action plane:first seed:seeds
all="scalar:scalar:0:10 onehot-seeds0-4:onehot:0:5 onehot-seeds5-9:onehot:5:5"
names=$(for part in $all; do echo -n "${part%%:*} "; done)
for name in ${PARTS:-}; do
  [[ " $names" == *" $name "* ]] || { echo "error: unknown part '$name' in PARTS (parts: ${names% })" >&2; exit 2; }
done
parts=""
for part in $all; do
  if [ -z "${PARTS:-}" ] || [[ " $PARTS " == *" ${part%%:*} "* ]]; then parts="$parts $part"; fi
done
for part in $parts; do
  IFS=: read -r dir plane first seeds <<< "$part"
  python experiments/sweep.py out="$runs/$dir" envs=tictactoe variants=$variants seed=$first \
    seeds=$seeds $net resnet_action_plane=$plane eval_second=true "${@:2}"
done
for part in $parts; do
  dir=${part%%:*}
  for opp in expert minimax; do
    [ -e "$here/eval256-$dir-$opp.json" ] || python experiments/evaluate.py \
      "$runs/$dir/tictactoe-0" eval_episodes=256 eval_second=true opponent=$opp \
      out="$here/eval256-$dir-$opp.json"
  done
done
# The scalar report is made from its run directory. Each onehot part's record (config, metrics,
# summary) is kept beside the results, so the onehot report is made from the repository,
# whichever sitting trained each part.
for part in $parts; do
  dir=${part%%:*}
  if [ "$dir" = scalar ]; then
    python experiments/report.py "$runs/scalar/tictactoe-0" --out "$here/scalar"
  else
    mkdir -p "$here/records/$dir"
    cp "$runs/$dir/tictactoe-0/"{config.json,metrics.csv,summary.json} "$here/records/$dir/"
  fi
done
python experiments/report.py "$here"/records/onehot-seeds* --out "$here/onehot"
for cell in scalar onehot; do
  python "$here/table.py" $cell > "$here/$cell-table.md"  # the rows of docs/results.md
  python "$here/table.py" $cell --differences > "$here/$cell-differences.md"  # against MuZero
done
