#!/bin/sh
# Repro: the stepper stage's seams.
# 1. `rig run impulse` on the stepper station. Expected: exit 2 before the stage moves ("impulse
#    is a DC-drive test: the stepper stage has no OPEN_LOOP", as `--controller smc` is refused
#    there). Seen: exit 3 after starting, "CommandRejected: UNKNOWN_COMMAND: the stage refused
#    OPEN_LOOP X" and "continue with: rig resume DIR" (which fails the same way).
# 2. `rig run random --unit SPEC:1 --station docs/station.stepper.toml`: a campaign unit is a DC
#    stage (its friction, motor, gains). Expected: exit 2 ("a campaign unit runs on the DC stage").
#    Seen: exit 0, "spec pass (stepper pass)": the unit's parameters dropped without a word,
#    run.json holds no unit and simulator_args ["--stage", "stepper"]: a "replay of unit 1" that is not.
# 3. A plant-sim --stage stepper started by hand behind a DC station (plant_sim = true): exit 3
#    ("the stage refused CONTROLLER") with "continue with: rig resume"; exit 2 and "the stage
#    runs open loop: use --controller stepper" would say what to do.
set -u
cd "$(dirname "$0")/../.."
out=$(mktemp -d)
.venv/bin/rig run impulse -o places=2 --station docs/station.stepper.toml --rerun off --out "$out/impulse" > "$out/1.log" 2>&1
echo "impulse on the stepper: exit $? | $(tail -2 "$out/1.log" | head -1)"
printf 'seed = 7\nunits = 2\ncontrollers = ["smc-ft"]\n[plans.random]\ncount = 5\n[vary]\n"friction.Fc" = { dist = "normal", mean = 1.34, std = 0.10 }\n' > "$out/spec.toml"
.venv/bin/rig run random --unit "$out/spec.toml:1" --station docs/station.stepper.toml --rerun off --out "$out/unit" > "$out/2.log" 2>&1
echo "--unit on the stepper: exit $? | $(grep -v '━' "$out/2.log" | tail -1)"
.venv/bin/python -c "import json,sys; d=json.load(open(sys.argv[1])); print('run.json:', d['controllers'], d['station']['simulator_args'], 'unit' in d)" "$out/unit/run.json"
