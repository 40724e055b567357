#!/bin/bash
# Hostile review round 14 (bus trust in lockstep: a second node speaking for the simulator or to it). Fixed (tests in
# tests/test_lockstep_readings.py): F1 (high) another host's SIM_CONTROL reset the simulator under a forged MOVE_DONE,
# which was then accepted (now ForeignNode: the rig's own SIM_CONTROLs never come back to it); F4 (medium) a frozen
# simulator kept "alive" by forged SIM_CLOCK running=1 answers hung the rig (now StageTimeout once a grant has not run
# at 4x real time); minor: a forged SIM_CLOCK at tick ~2^40 crashed the next grant with cantools' EncodeError (now
# ForeignNode: a tick behind the clock or past the grant is not the simulator's), and a second, different SIM_CLOCK to
# one request is ForeignNode too.
# Left (pre-existing, also free running): F2/F3 a lost MOVE_DONE_TIME plus a forged time half from a second node that
# watches the bus pairs with the stage's real MOVE_DONE (wrong settle time and tick; the plan then reads the reference
# at the wrong tick and records a wrong row). F1 'free': a plain StageClient on a free-running plant-sim (no rig
# lockstep) does not watch the simulator's IDs.
# Expected now: f1 lockstep, f4 forge, r_refused bigtick RAISED/StageTimeout; f2, f3 still WRONG (open).
# Run: bash benchmarks/repro/hostile14/repro.sh (this checkout's .venv)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
export NUMBA_CPU_NAME=generic PYTHONPATH="$ROOT:$E"
cd "$E" || exit 1
for a in "f1_reset_forged_done.py lockstep" "f1_reset_forged_done.py free" "f4_frozen_sim_kept_alive.py forge" \
         "r_refused.py bigtick" "f2_lost_time_half_forged.py lockstep" "f3_plan_row_wrong.py"; do
    echo "== $a"
    timeout 120 "$ROOT/.venv/bin/python" $a 2>&1 | tail -2
done
