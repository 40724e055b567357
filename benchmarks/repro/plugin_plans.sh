#!/bin/sh
# Repro: plugin plans that misbehave (benchmarks/repro/hostile_plans). Expected for each: one
# clear line naming the plan and what it did, no traceback, exit 2 (a plan that cannot be
# used: checked before the stage moves where it can be) or 3; never 0 or 1 (those are verdicts).
# Seen (exit, last line):
#   hostile-exit        0  (no verdict line; summary.json says outcome "aborted": SystemExit: 0)
#   hostile-raises      1  traceback, ZeroDivisionError: the plan's own bug
#   hostile-garbage     1  traceback, TypeError: '>=' not supported between 'str' and 'float'
#   hostile-bad-row     1  traceback, KeyError: 'controller'; the bad row is already in results.csv,
#                          so `rig resume` refuses the folder (exit 2): its good row is stranded
#   hostile-bad-option  3  after the stage moved: "target 40.0000 mm ... beyond travel" (the
#                          option's default 500 is outside its own range 1..100, never checked),
#                          then "continue with: rig resume", which cannot help
#   hostile-clash-option 0 pass: the plan's own `telemetry_divider` option (a str) silently
#                          replaced by the rig's common one
set -u
cd "$(dirname "$0")/../.."
.venv/bin/pip install -q -e benchmarks/repro/hostile_plans
out=$(mktemp -d)
for plan in hostile-exit hostile-raises hostile-garbage hostile-bad-row hostile-bad-option hostile-clash-option; do
    .venv/bin/rig run $plan --rerun off --out "$out/$plan" > "$out/$plan.log" 2>&1
    echo "$plan: exit $? | $(grep -v '━' "$out/$plan.log" | grep -v '^\s*$' | tail -1)"
done
.venv/bin/rig resume "$out/hostile-bad-row" --rerun off > /dev/null 2>&1; echo "rig resume hostile-bad-row: exit $?"
