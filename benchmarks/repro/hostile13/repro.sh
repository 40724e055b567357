#!/bin/bash
# Hostile review round 13 (run folders: hard kills, edited files, compare). Fixed (tests in tests/test_run_dirs.py):
# F1 (high) run.sha256 cut to its first digest made the folder pass as an older rig's, so an extras.json stripped of
# its seal and of _rows_sha256 let an edited row through as a PASS (test_a_run_sha256_cut_to_its_first_digest_is_refused,
# test_extras_json_stripped_of_its_seal_or_of_a_rows_digest_is_refused); F3 (medium) a resume of a run killed before
# its first row was not listed in summary.json 'resumed' (test_a_resume_of_a_run_killed_before_its_first_row_is_a_session);
# F4a (low) a SIGTERM in the instant after the verdict line exited 143 (now the verdict's code).
# Left: F2 the seal is an unkeyed sha256 (a forger who recomputes it is not caught: README says so); F4b compare's
# caution for a controller with no rows yet says "the other run has none of that name".
# Expected now: F1 'run.sha256 holds one digest where the rig writes two', rc 2.
# Run: bash benchmarks/repro/hostile13/repro.sh (this checkout's .venv; works in /tmp/h13r)
E=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$E/../../.." && pwd)
rm -rf /tmp/h13r && mkdir -p /tmp/h13r && cd /tmp/h13r || exit 1
R="nice -n 10 $ROOT/.venv/bin/rig"
PY="$ROOT/.venv/bin/python"
$R run random -o count=20 --controller smc-ft,smc --seed 3 --out A --rerun off > /dev/null 2>&1
echo "== F1: run.sha256 cut to one line, extras.json unsealed, a failed row made to pass"
cp -r A B1 && head -1 A/run.sha256 > B1/run.sha256
$PY - <<'PY'
import csv, json
e = json.load(open("B1/extras.json"))
for k in ("_run", "_created", "_digest", "_rows_sha256"):
    e.pop(k, None)
json.dump(e, open("B1/extras.json", "w"))
rows = list(csv.DictReader(open("B1/results.csv")))
for r in rows:
    if r["pass"] == "False":
        r["error_um"], r["pass"] = "0.5", "True"
        r["reference_mm"] = repr(float(r["target_mm"]) + 0.0005)
w = csv.DictWriter(open("B1/results.csv", "w", newline=""), fieldnames=list(rows[0]))
w.writeheader(); w.writerows(rows)
PY
$R report B1; echo "rc=$?"
