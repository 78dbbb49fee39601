#!/bin/bash
# Issue 6, session 8: resume the Cartpole cell of the grid from its checkpoint, timed.
cd /work/main
source /work/venv/bin/activate
echo "start $(date -u +%FT%TZ) $(date +%s)"
/usr/bin/time -v python experiments/sweep.py out=runs/grid7 envs=cartpole \
  variants=muzero,m0off,m0gb,m0offv,m0all,decay,decay_vp seeds=10
echo "cartpole exit $? $(date -u +%FT%TZ) $(date +%s)"
