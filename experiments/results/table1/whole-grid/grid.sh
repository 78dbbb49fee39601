#!/bin/bash
# The whole Table 1 grid, measured in sequence on an otherwise idle machine (venv active).
# It ran as runs/grid7.sh (its out= is runs/grid7).
cd "$(git rev-parse --show-toplevel)" || exit 1
echo "start $(date -u +%FT%TZ) $(date +%s)"
/usr/bin/time -v python experiments/sweep.py out=runs/grid7 envs=minigrid ns=3,4,5,6 \
  variants=muzero,m0off,m0gb,m0offv,m0all,decay seeds=6 || exit 1
echo "minigrid done $(date -u +%FT%TZ) $(date +%s)"
# network=fc: the fully connected 8-unit net this cell ran, then the TicTacToe preset
/usr/bin/time -v python experiments/sweep.py out=runs/grid7 envs=tictactoe \
  variants=muzero,m0off,m0gb,m0offv,m0all,decay seeds=10 network=fc || exit 1
echo "tictactoe done $(date -u +%FT%TZ) $(date +%s)"
/usr/bin/time -v python experiments/sweep.py out=runs/grid7 envs=cartpole \
  variants=muzero,m0off,m0gb,m0offv,m0all,decay,decay_vp seeds=10
echo "cartpole exit $? $(date -u +%FT%TZ) $(date +%s)"
