#!/bin/bash
# rig report trusts extras.json's measured values and results.csv rows of another seed: fail -> pass, exit 0.
. "$(dirname "$0")/common.sh"
$RIG run profile --controller pid --rerun off --out PR1 2>&1 | tail -1      # fails: speed ripple 3.35 > 2 mm/s
cp -r PR1 PR1x
python3 -c "import json; p='PR1x/extras.json'; e=json.load(open(p)); e['pid']['speed_ripple_mm_s']=1.0; json.dump(e,open(p,'w'))"
$RIG report PR1x | head -1; echo "extras.json edited: exit ${PIPESTATUS[0]}"
$RIG run random -o count=3 --controller smc --seed 0 --rerun off --out S0 2>&1 | tail -1   # fails
$RIG run random -o count=3 --controller smc --seed 1 --rerun off --out S1 2>&1 | tail -1   # passes
cp -r S0 S0x; cp S1/results.csv S1/extras.json S0x/
$RIG report S0x | head -1; echo "seed 1's rows in seed 0's run: exit ${PIPESTATUS[0]}"; grep '^- seed' S0x/report.md
