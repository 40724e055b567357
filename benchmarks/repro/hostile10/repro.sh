#!/bin/bash
# Hostile review round 10 (run folders and rig compare). Fixed: F1 results.csv copied from a run of other
# gains passed under this run's settings; F3 compare said "no change" (exit 0) for a worsening too few targets
# can show, unsaid; F4 a second --pair for one A controller dropped the first (and its regression); F6 a pass
# column contradicting error_um was accepted. Open (see the closing note): F2 an extras.json stripped of its
# seal turns off the cut-rows check; F5 run.json's created/version/git_revision are outside run.sha256.
# Expected now: F1 rc 2 ("the smc rows are not the ones it finished with"), F3 rc 0 with "take care: ... too few
# targets to tell", F4 rc 2 ("one pair per controller"), F6 rc 2 ("pass is ... the row was changed").
# Run: bash benchmarks/repro/hostile10/repro.sh (this checkout's .venv; works in /tmp/h10r)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
rm -rf /tmp/h10r && mkdir -p /tmp/h10r && cd /tmp/h10r || exit 1
R="nice -n 10 $ROOT/.venv/bin/rig"
G="-o smc.p1=1 -o smc.p2=0.0077 -o smc.mu=1.068"
$R run random -o count=6 --controller smc --rerun off --out D $G -o smc.d=0.0001 > /dev/null 2>&1
$R run random -o count=6 --controller smc --rerun off --out E $G -o smc.d=0.00001 > /dev/null 2>&1
echo "== F1: another run's results.csv (other gains) in a failing run's folder"
cp -r D D2 && cp E/results.csv D2/
$R report D2 > /dev/null; echo "report rc=$?"
echo "== F3: every target failing in B, 2 targets each"
$R run random -o count=2 --controller smc --rerun off --out E2 $G -o smc.d=0.00001 > /dev/null 2>&1
$R run random -o count=2 --controller smc --rerun off --out D2b $G -o smc.d=0.0001 > /dev/null 2>&1
$R compare E2 D2b | grep -a "take care\|no change\|regressed"; echo "compare rc=${PIPESTATUS[0]}"
echo "== F4: --pair smc=smc --pair smc=smc-ft"
$R compare E D --pair smc=smc --pair smc=smc-ft; echo "compare rc=$?"
echo "== F6: a pass column that contradicts error_um"
cp -r E Ep && sed -i 's/,True,/,False,/' Ep/results.csv
$R report Ep > /dev/null; echo "report rc=$?"
