#!/bin/bash
# rig run --jobs 2: SIGKILL one controller's plant-sim mid-run. The rig exits 3 with its one line
# ("the stage died: ..."), but sometimes first prints a Python traceback from the
# "plant-sim watchdog" thread (rig/connection.py watch -> bus.shutdown() -> slcan close() writes
# "C" to a pty whose other end is gone -> CanOperationError). It is a race: loop until seen.
# Usage: benchmarks/repro/jobs_dead_stage_traceback.sh [attempts]   (from the repo root)
RIG=${RIG:-.venv/bin/rig}
WORK=$(mktemp -d)
for i in $(seq 1 "${1:-8}"); do
  out=$WORK/run$i
  $RIG run random -o count=30 --controller pid,smc-ft --jobs 2 --out "$out" --rerun off >"$out.txt" 2>&1 &
  rig=$!
  # wait for the first finished target, then kill the first stage listed in plant-sim.log
  until [ -s "$out/plant-sim.log" ] && [ "$(wc -l <"$out/results.csv" 2>/dev/null || echo 0)" -ge ${AT_LINES:-3} ]; do sleep 0.05; done
  sim=$(grep -o '"pid": [0-9]*' "$out/plant-sim.log" | head -1 | awk '{print $2}')
  kill -KILL "$sim"
  wait $rig; rc=$?
  tb=$(grep -c Traceback "$out.txt")
  echo "attempt $i: rc=$rc tracebacks=$tb last: $(tail -1 "$out.txt" | cut -c1-120)"
  if [ "$tb" -gt 0 ]; then
    echo "REPRODUCED: a traceback on a dead stage (expected: exit 3 and one line only):"
    grep -B2 -A1 "^Traceback\|Error:" "$out.txt" | head -20
    exit 1
  fi
done
echo "not reproduced in ${1:-8} attempts"
