#!/bin/sh
# Repro: command-line inputs that give a traceback, a verdict's exit code or no answer.
# Expected for each: one line and exit 2 (before any stage moves).
#   rig run random --junit DIR       seen: the run passes (summary.json "pass"), then a traceback
#                                    (IsADirectoryError) and exit 1 (= "a spec limit did not hold")
#   rig compare A B --alpha nan      seen: traceback (ValueError: Quantiles must be in [0, 1]), exit 1 (= "regressed")
#   rig compare A B --alpha 2 / 0    seen: accepted; with 3-target runs of seeds 0 and 3 --alpha 2 calls it
#                                    a regression (exit 1): every difference counts as significant
#   rig campaign SPEC --scheduler nonsense   seen: traceback (ValueError: missing port number), exit 1
#   rig campaign SPEC with units = 10**12    seen: no output at all for > 150 s (killed); 2 expected at once
set -u
cd "$(dirname "$0")/../.."
out=$(mktemp -d)
.venv/bin/rig run random -o count=3 --rerun off --out "$out/a" > /dev/null 2>&1
.venv/bin/rig run random -o count=3 --seed 3 --rerun off --out "$out/b" > /dev/null 2>&1
.venv/bin/rig run random -o count=3 --rerun off --out "$out/c" --junit "$out" > "$out/1.log" 2>&1
echo "run --junit DIR: exit $? | $(tail -1 "$out/1.log")"
.venv/bin/rig compare "$out/a" "$out/b" --alpha nan > "$out/2.log" 2>&1; echo "compare --alpha nan: exit $? | $(tail -1 "$out/2.log")"
.venv/bin/rig compare "$out/a" "$out/b" --alpha 2 > /dev/null 2>&1; echo "compare --alpha 2: exit $?"
printf 'seed = 7\nunits = 2\ncontrollers = ["smc-ft"]\n[plans.random]\ncount = 5\n' > "$out/spec.toml"
.venv/bin/rig campaign "$out/spec.toml" --scheduler nonsense --out "$out/s" > "$out/3.log" 2>&1; echo "--scheduler nonsense: exit $? | $(tail -1 "$out/3.log")"
sed 's/units = 2/units = 1000000000000/' "$out/spec.toml" > "$out/huge.toml"
timeout 60 .venv/bin/rig campaign "$out/huge.toml" --workers 1 --out "$out/h" > "$out/4.log" 2>&1; echo "units = 10**12: exit $? (124: still silent after 60 s) | $(tail -1 "$out/4.log")"
