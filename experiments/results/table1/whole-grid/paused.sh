#!/bin/bash
# Run "$@" with the grid sweep stopped (SIGSTOP), logging the pause to runs/grid7-pauses.log
# (committed here as pauses.log). It ran as runs/paused.sh.
cd "$(git rev-parse --show-toplevel)" || exit 1
pg=$(pgrep -f "runs/grid7-c[p]2.sh\|runs/grid7.sh" | head -1)
pids=$(pgrep -f "experiments/sweep.py out=runs/grid7")
t0=$(date +%s.%N)
kill -STOP $pids
echo "stop $(date -u +%FT%TZ) pids=$pids" >> runs/grid7-pauses.log
"$@"
rc=$?
kill -CONT $pids
t1=$(date +%s.%N)
echo "cont $(date -u +%FT%TZ) paused_s=$(echo "$t1 - $t0" | bc) cmd=$*" >> runs/grid7-pauses.log
exit $rc
