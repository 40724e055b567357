#!/bin/bash
# Hostile review round 15 (the kernel's exactness: samples passed over while every axis holds, and the
# creep an axis at rest no longer integrates). Fixed (tests in tests/test_kernel.py):
# C1 (medium, pre-existing, hold band on) the sample that arms an SMC axis' settled hold again, after a nudge
#    out of its band, was passed over: the hold re-armed late, with gains sent meanwhile (c1_rearm.py);
# C2 (high, new in 2026.12-6) the rest criterion's creep estimate took the bristles' full stiffness: an axis at
#    rest with them loaded near stiction (a drive test, a push) crept on 2.6-50 nm and could change its count
#    (c2_openloop_default.py, c2_push_default.py, c2_flat.py; c2_olscan.py scans 720 drive tests, ~2 min);
# C3 (low, pre-existing) a frictionless axis under a few tens of nV was 'at rest' after one sample (c2_frictionless.py);
# S1 (medium, pre-existing since 9b960a9) OPEN_LOOP drove its volts for half its ticks while the axis moved
#    (side_openloop_ticks.py).
# Expected now: c1 'trace(1) == batch: True'; c2 creeps under 1 nm, no count changes (or no rest printed: none
# declared early); c3 'resting 0'; s1 'for 100 samples'.
# Run: bash benchmarks/repro/hostile15/repro.sh (this checkout's .venv)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
export NUMBA_CPU_NAME=generic PYTHONPATH="$ROOT:$E"
cd "$E" || exit 1
for a in c1_rearm.py c2_openloop_default.py c2_push_default.py c2_flat.py c2_frictionless.py side_openloop_ticks.py; do
    echo "== $a"
    timeout 300 "$ROOT/.venv/bin/python" $a 2>&1 | tail -4
done
