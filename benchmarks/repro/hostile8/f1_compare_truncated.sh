#!/bin/bash
# rig compare ignores extras.json's row counts and trusts summary.json: rows deleted from B's results.csv
# turn "regressed" (exit 1) into "improved" (exit 0), with no caution.
. "$(dirname "$0")/common.sh"
$RIG run random -o count=40 --controller smc-ft --rerun off --out A40 >/dev/null 2>&1
$RIG run random -o count=40 --controller smc    --rerun off --out B40 >/dev/null 2>&1
$RIG compare A40 B40 >/dev/null; echo "honest compare: exit $?"
cp -r B40 B40cut
python3 - <<'PY'
import csv
rows = list(csv.reader(open("B40/results.csv")))
w = csv.writer(open("B40cut/results.csv", "w", newline=""))
w.writerow(rows[0]); [w.writerow(r) for r in rows[1:] if abs(float(r[8])) <= 1.3]   # keep the good targets only
PY
$RIG compare A40 B40cut | tail -3 | cut -c1-220; echo "tampered compare: exit ${PIPESTATUS[0]}"
$RIG report B40cut >/dev/null 2>&1; echo "rig report B40cut: exit $? (4 = incomplete: report sees the cut)"
