#!/bin/bash
# Hostile review round 11 (campaign files, rounding, real-stage resumes, compare, command line). Fixed:
# F1 a campaign summary's 'passed' was taken without scoring it from its targets; F2 a task file saved again
# by pandas (no task metadata) counted under another controller; F3 a row's pass came from the unrounded error,
# the verdict from the rounded one; F4 a real-stage resume scored the rows it kept unchecked, unsaid; F5 extras.json
# of another run of the same spec was taken as this run's; F6 compare left controllers out silently; F7 random's
# paper verdict ignored span_mm; F8/F9 a superscript digit in --unit or a --rerun port; F10 --seed beside --unit
# was dropped silently; F11 telemetry_divider was left out of compare's option caution.
# Expected now: F1 and F2 'running random smc unit N again' then 'random smc: 0/2 units pass', rc 1; F3 the edge
# row's pass False, rc 1; F4 a line 'resumed on a real stage: N of smc rows ... unchecked'; F5 rc 2 'is another
# run's (one begun'; F6 'smc of P_A: not compared (no --pair names it)'; F7 'paper not compared'; F8 rc 2 one line;
# F10 rc 2 'disagree'.
# Run: bash benchmarks/repro/hostile11/repro.sh (this checkout's .venv; works in /tmp/h11r)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
rm -rf /tmp/h11r && mkdir -p /tmp/h11r && cd /tmp/h11r || exit 1
R="nice -n 10 $ROOT/.venv/bin/rig"
PY="$ROOT/.venv/bin/python"
cat > camp.toml <<'TOML'
seed = 7
units = 2
controllers = ["smc", "smc-ft"]
required_yield = 1.0
retries = 0
[plans.random]
count = 5
[vary]
"friction.Fc" = { dist = "normal", mean = 1.34, std = 0.10, low = 0.9, high = 1.8 }
TOML
$R campaign camp.toml --out C1 --workers 1 > /dev/null 2>&1
echo "== F1: summary files of smc said to pass"
cp -r C1 C4 && $PY -c "
import pyarrow as pa, pyarrow.parquet as pq
for u in ['00000', '00001']:
    p = f'C4/summary/plan=random/controller=smc/unit-{u}.parquet'; t = pq.read_table(p)
    pq.write_table(t.set_column(t.schema.get_field_index('passed'), 'passed', pa.array([True])), p)"
$R campaign camp.toml --out C4 --workers 1 2>&1 | grep -a "again\|random smc:"; echo "campaign rc=${PIPESTATUS[0]}"
echo "== F2: smc-ft's files saved by pandas in smc's place"
cp -r C1 C3 && $PY -c "
import pandas as pd
for u in ['00000', '00001']:
    for part in ['summary', 'targets']:
        pd.read_parquet(f'C3/{part}/plan=random/controller=smc-ft/unit-{u}.parquet').to_parquet(
            f'C3/{part}/plan=random/controller=smc/unit-{u}.parquet', index=False)"
$R campaign camp.toml --out C3 --workers 1 2>&1 | grep -a "again\|random smc:" | head -3; echo "campaign rc=${PIPESTATUS[0]}"
echo "== F3: a tolerance between the error and its rounding"
$R run random -o count=6 --controller smc-ft --rerun off --out T2 -o tolerance_um=1.7477349999 > /dev/null 2>&1
grep -a "1.747735" T2/results.csv; $R report T2 > /dev/null; echo "report rc=$?"
echo "== F5, F4: a hand-started plant-sim as a real bench"
$ROOT/.venv/bin/plant-sim --transport slcan --slcan-ports 1 --speed max --seed 0 > bench.json 2> bench.err &
SIM=$!
for i in $(seq 1 100); do grep -q telemetry bench.json 2>/dev/null && break; sleep 0.1; done
CAN=$($PY -c "import json; print(json.load(open('bench.json'))['can'][0])")
TEL=$($PY -c "import json; print(json.load(open('bench.json'))['telemetry'])")
printf 'name = "bench-fake"\n[can]\ninterface = "slcan"\nchannel = "%s"\nbitrate = 1000000\n[telemetry]\nport = "%s"\n' "$CAN" "$TEL" > real.toml
$R run random -o count=6 --controller smc --rerun off --station real.toml --out R1 > /dev/null 2>&1
$R run random -o count=6 --controller smc --rerun off --station real.toml --out R4 > /dev/null 2>&1
cp -r R1 R1c && cp R4/results.csv R4/extras.json R1c/
$R report R1c 2>&1 | tail -1; echo "report rc=${PIPESTATUS[0]}"
$R run random -o count=40 --controller smc --rerun off --station real.toml --out R3 > r3.out 2>&1 &
RIG=$!
for i in $(seq 1 600); do [ "$(($(cat R3/results.csv 2>/dev/null | wc -l) - 1))" -ge 5 ] && break; sleep 0.05; done
kill -TERM $RIG; wait $RIG
$R resume R3 --station real.toml 2>&1 | grep -a "unchecked"
kill $SIM
echo "== F6: --pair naming one controller"
$R run random -o count=30 --controller smc,smc-ft --rerun off --jobs 1 --out P_A > /dev/null 2>&1
$R run random -o count=30 --controller smc,smc-ft --rerun off --jobs 1 -o smc.p1=1 -o smc.p2=0.0077 -o smc.mu=1.068 \
   -o smc.d=0.0001 --out P_C > /dev/null 2>&1
$R compare P_A P_C --pair smc-ft=smc-ft 2>&1 | grep -a "not compared"; echo "compare rc=${PIPESTATUS[0]}"
echo "== F7: Table III targets within +-10 um"
$R run random -o count=1000 -o span_mm=0.01 --controller smc-ft --rerun off --out SP 2>&1 | tail -1
echo "== F8, F10: --unit with a superscript digit, --seed beside --unit"
$R run random --unit 'camp.toml:²' --controller smc --rerun off --out U0; echo "run rc=$?"
$R run random --unit camp.toml:0 --seed 5 --controller smc --rerun off --out U1; echo "run rc=$?"
