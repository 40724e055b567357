#!/bin/bash
# Hostile review round 9 (the run-folder guards of round 8): F1 a simulated station's run with added
# plant-sim arguments could not be resumed; F2 a stepper-station run refused the advised `rig resume DIR`;
# F3 compare passed a candidate whose stage died; F4 control characters in names reached the terminal.
# All four are fixed (expected now: resumes rc 0, compare rc 2 naming --partial, names escaped).
# Run: bash benchmarks/repro/hostile9/repro.sh (this checkout's .venv; works in /tmp/h9e)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
rm -rf /tmp/h9e && mkdir -p /tmp/h9e && cd /tmp/h9e && source "$ROOT/.venv/bin/activate"
printf 'name = "sim dc bench"\n[simulator]\nstage = "dc"\n' > simdc.toml
echo '{"friction.Fc": 1.3}' > p.json
echo "== F1: simulated station + --plant-sim-arg: rig resume refused both ways"
nice -n 10 $E/intr.sh sd1 2 TERM rig run random -o count=30 --rerun off --station simdc.toml --plant-sim-arg=--params-json=p.json --out sd1
rig resume sd1 --station simdc.toml; echo "resume --station rc=$?"
rig resume sd1; echo "resume (no --station) rc=$?"
echo "== F2: stepper station: the advised 'rig resume DIR' is refused"
nice -n 10 $E/intr.sh st2 3 TERM rig run random -o count=600 --rerun off --station "$ROOT/docs/station.stepper.toml" --out st2
rig resume st2; echo "resume rc=$?"
echo "== F3: compare passes a candidate whose stage died after a few targets"
nice -n 10 rig run random -o count=200 --controller smc --rerun off --out A 2>&1 | tail -1
nice -n 10 $E/killsim.sh B 12 KILL rig run random -o count=200 --controller smc --rerun off --out B
rig compare A B --junit cmp.xml; echo "compare rc=$?"; grep -o 'tests="[0-9]*" failures="[0-9]*"' cmp.xml | head -1
echo "== F4: control characters in folder names reach the terminal raw in rig compare"
cp -r A $'A\e[31mRED\nline2'
rig compare A $'A\e[31mRED\nline2' 2>&1 | cat -v | grep -a "care\|RED\|line2"
