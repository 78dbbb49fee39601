#!/bin/bash
# Resume the grid's Cartpole cell from its checkpoint, timed (it was stopped with Ctrl-C after
# 22 of its 50 calls). It ran as runs/grid7-cp2.sh, with the venv active.
cd "$(git rev-parse --show-toplevel)" || exit 1
echo "start $(date -u +%FT%TZ) $(date +%s)"
/usr/bin/time -v python experiments/sweep.py out=runs/grid7 envs=cartpole \
  variants=muzero,m0off,m0gb,m0offv,m0all,decay,decay_vp seeds=10
echo "cartpole exit $? $(date -u +%FT%TZ) $(date +%s)"
