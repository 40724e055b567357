#!/bin/bash
# rig compare A B C where C is the only run of its plan: C is silently left out (exit 0, not mentioned).
. "$(dirname "$0")/common.sh"
$RIG run random -o count=12 --controller smc-ft --rerun off --out A  >/dev/null 2>&1
$RIG run random -o count=12 --controller smc-ft --seed 3 --rerun off --out A2 >/dev/null 2>&1
$RIG run profile --controller pid --rerun off --out PR1 >/dev/null 2>&1   # fails its spec
$RIG compare A A2 PR1 2>&1 | grep -ci "PR1\|profile"; echo "^ lines naming PR1; compare exit ${PIPESTATUS[0]}"
