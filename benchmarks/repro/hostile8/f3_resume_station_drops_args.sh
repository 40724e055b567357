#!/bin/bash
# rig resume DIR --station sim.toml ([simulator] station named "simulated") drops the run's recorded
# simulator_args (--params-json, a --unit's parameters, --drop-rate): verdict flips, report still names them.
. "$(dirname "$0")/common.sh"
echo '{"firmware.fine_tune_max_loops": 0}' > p2.json
printf 'name = "simulated"\n[simulator]\nstage = "dc"\n' > dc.toml
($RIG run random -o count=5 --controller pid,smc-ft --jobs 1 --rerun off --out PJ2 --plant-sim-arg=--params-json=$W/p2.json >/dev/null 2>&1 &)
interrupt_after PJ2 pid 5
$RIG resume PJ2 --station dc.toml 2>&1 | tail -1; echo "resume --station dc.toml: exit ${PIPESTATUS[0]} (p2.json untouched; uninterrupted run fails, exit 1)"
grep "station:" PJ2/report.md
