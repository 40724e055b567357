#!/bin/bash
# rig run --jobs 2: SIGSTOP the second controller's plant-sim right after it is listed in plant-sim.log
# for 4.5 s, then SIGCONT. The rig exits 3 (right); what it prints depends on where the stage was:
#  - still being set up (seen once):
#    rig: cannot reach the stage (the simulated stage, telemetry None): no answer ... to SIM_CONTROL ...
#    "telemetry None" leaks a Python None, it names neither the controller nor the plant-sim pid, and
#    unlike every other stop it does not say "continue with: rig resume DIR" (resume does work);
#  - measuring: two lines, the first a class name: "StageTimeout: no answer ... to SIM_CONTROL ...".
# A stage stopped mid-measurement (> 5.9 s) instead prints two lines, the first starting with a
# class name: "StageFrozen: the stage stopped answering: ...".
# Usage: benchmarks/repro/jobs_stopped_stage_message.sh   (from the repo root)
RIG=${RIG:-.venv/bin/rig}
out=$(mktemp -d)/run
$RIG run random -o count=30 --controller pid,smc-ft --jobs 2 --out "$out" --rerun off >"$out.txt" 2>&1 &
rig=$!
until [ "$(grep -c '"pid"' "$out/plant-sim.log" 2>/dev/null)" = 2 ]; do sleep 0.02; done
sim=$(grep -o '"pid": [0-9]*' "$out/plant-sim.log" | sed -n 2p | awk '{print $2}')
kill -STOP "$sim"; sleep 4.5; kill -CONT "$sim" 2>/dev/null
wait $rig; echo "rc=$?"
grep -v '━' "$out.txt"
