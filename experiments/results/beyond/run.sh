#!/usr/bin/env bash
# The method beyond the paper's three games, on library environments (the extras:
# pip install -e ".[pgx,gymnax]").
# - Connect Four (pgx:connect_four, its preset: muzero-general's connect4 network, 50
#   simulations): muzero, m0offv and decay x 6 seeds, 10k train steps (the preset's 25k
#   shortened for two CPU cores), test games against the 2-ply search opponent with MuZero
#   moving first and second; then each final checkpoint plays 64 games per seed and side
#   against random and against the 2-ply opponent.
# - Acrobot-v1 (gymnax:Acrobot-v1): muzero and decay x 6 seeds, 15k train steps, with the
#   paper's Cartpole settings (support_size=10: values to about -120, where a 500-step episode
#   returns -259) and with its preset's support_size=20 (values to about -400).
# Resumable: run it again to continue. Keys after RUNS_DIR go to every sweep.
#   bash experiments/results/beyond/run.sh [RUNS_DIR] [key=value ...]
set -euo pipefail
cd "$(dirname "$0")/../../.."
runs=${1:-runs/beyond}
here=experiments/results/beyond
python experiments/sweep.py out="$runs/connect_four" envs=pgx:connect_four \
  variants=muzero,m0offv,decay seeds=6 steps=10000 eval_second=true "${@:2}"
python experiments/sweep.py out="$runs/acrobot" envs=gymnax:Acrobot-v1 variants=muzero,decay \
  seeds=6 steps=15000 support_size=10 "${@:2}"
python experiments/sweep.py out="$runs/acrobot-support20" envs=gymnax:Acrobot-v1 \
  variants=muzero,decay seeds=6 steps=15000 support_size=20 "${@:2}"
for opp in random ply2; do
  [ -e "$here/eval64-connect_four-$opp.json" ] || python experiments/evaluate.py \
    "$runs/connect_four/pgx-connect_four-0" eval_episodes=64 eval_second=true opponent=$opp \
    out="$here/eval64-connect_four-$opp.json"
done
python experiments/report.py "$runs/connect_four/pgx-connect_four-0" --out "$here/connect_four"
python experiments/report.py "$runs/acrobot/gymnax-Acrobot-v1-0" --out "$here/acrobot"
python experiments/report.py "$runs/acrobot-support20/gymnax-Acrobot-v1-0" \
  --out "$here/acrobot-support20"
