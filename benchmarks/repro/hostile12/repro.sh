#!/bin/bash
# Hostile review round 12 (a check of round 11's fixes). Fixed: H1 campaign.json without 'version' turned off
# the check that each task file says which task it is (another campaign's smc-ft files passed as smc); H2 files
# of no task of the spec (another spec's partition, a '(copy)' file) were counted in the yield; M1 --unit with
# another --params-json dropped one silently; M2 compare said 'no change' for a B failing its limits where A
# passed; L1 compare did not say rows a real-stage resume scored unchecked. Fixed since (tests in
# tests/test_run_dirs.py): L2 a resume session killed hard was not listed in summary.json 'resumed'
# (test_a_resume_session_is_in_extras_json_before_it_measures); an extras.json stripped of its seal in a
# folder begun by a sealing rig was read as an older rig's
# (test_extras_json_stripped_of_its_seal_is_refused_unless_an_older_rig_began_the_folder).
# Expected now: H1 'does not say which task it was written for ... running random smc unit N again', then
# 'random smc: 0/2 units pass', rc 1; H2 '... are no task of this campaign and are not counted', rc 0;
# M1 rc 2 'clash'.
# Run: bash benchmarks/repro/hostile12/repro.sh (this checkout's .venv; works in /tmp/h12r)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
rm -rf /tmp/h12r && mkdir -p /tmp/h12r && cd /tmp/h12r || exit 1
R="nice -n 10 $ROOT/.venv/bin/rig"
PY="$ROOT/.venv/bin/python"
cat > c1.toml <<'TOML'
seed = 7
units = 2
controllers = ["smc", "smc-ft"]
required_yield = 1.0
[plans.random]
count = 5
[vary]
"friction.Fc" = { dist = "tolerance", pct = 5 }
TOML
sed 's/\["smc", "smc-ft"\]/["smc-ft"]/' c1.toml > c2.toml
sed 's/\["smc", "smc-ft"\]/["smc"]/' c1.toml > c3.toml
$R campaign c1.toml --out C1 --workers 1 > /dev/null 2>&1
$R campaign c2.toml --out C2 --workers 1 > /dev/null 2>&1
$R campaign c3.toml --out C3 --workers 1 > /dev/null 2>&1
echo "== H1: smc-ft's files re-saved in smc's place, 'version' taken out of campaign.json"
(cd C3 && $PY -c "
import json, pandas as pd
for part in ('summary', 'targets'):
    for u in ('00000', '00001'):
        pd.read_parquet(f'../C1/{part}/plan=random/controller=smc-ft/unit-{u}.parquet').to_parquet(
            f'{part}/plan=random/controller=smc/unit-{u}.parquet', index=False)
d = json.load(open('campaign.json')); d.pop('version'); json.dump(d, open('campaign.json', 'w'))")
$R campaign c3.toml --out C3 --workers 1 2>&1 | grep -a "again\|random smc:" | head -3; echo "campaign rc=${PIPESTATUS[0]}"
echo "== H2: another spec's partition and a file manager's copy in a passing campaign"
cp -r C2 C2a
cp -r C1/summary/plan=random/controller=smc C2a/summary/plan=random/
cp "C2a/summary/plan=random/controller=smc-ft/unit-00000.parquet" "C2a/summary/plan=random/controller=smc-ft/unit-00000 (copy).parquet"
$R campaign c2.toml --out C2a --workers 1 2>&1 | grep -a "no task\|random smc\|campaign:"; echo "campaign rc=${PIPESTATUS[0]}"
echo "== M1: --unit with other parameters"
$R run random --unit c2.toml:1 -o count=3 --rerun off --out U1 '--plant-sim-arg=--params-json={"friction.Fc":3.0}'; echo "run rc=$?"
