#!/bin/bash
# --plant-sim-arg=--params-json=FILE: run.json keeps only the path. Edit the file between run and resume:
# the controller not yet started is measured on another stage, the verdict flips fail -> pass.
. "$(dirname "$0")/common.sh"
echo '{"firmware.fine_tune_max_loops": 0}' > p.json
$RIG run random -o count=5 --controller pid,smc-ft --jobs 1 --rerun off --out REF --plant-sim-arg=--params-json=$W/p.json 2>&1 | tail -1; echo "uninterrupted: exit ${PIPESTATUS[0]}"
($RIG run random -o count=5 --controller pid,smc-ft --jobs 1 --rerun off --out PJ --plant-sim-arg=--params-json=$W/p.json >/dev/null 2>&1 &)
interrupt_after PJ pid 5
echo '{"firmware.fine_tune_max_loops": 3}' > p.json
$RIG resume PJ 2>&1 | tail -1; echo "resumed after editing p.json: exit ${PIPESTATUS[0]}"
grep "station:" PJ/report.md
