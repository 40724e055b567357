"""Repro: `rig report` (and the end of `rig run`) of a random run in which one target was missed
by 12 mm (a move stopped short: another host's STOP, a stall). Expected: exit 1 (the target
failed) within seconds. Seen: the rig spends minutes in matplotlib's hist() (rig/figures.py
_histograms: the bins span the whole error range at a fine width) and writes no report;
faults.py counts it as a hang (> 60 s)."""
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

root = Path(__file__).resolve().parents[2]
out = Path(tempfile.mkdtemp(prefix="far-miss-")) / "run"
rig = [sys.executable, "-m", "rig.cli"]
subprocess.run([*rig, "run", "random", "-o", "count=8", "--seed", "2", "--rerun", "off", "--out", str(out)], cwd=root,
               capture_output=True, check=False)
df = pd.read_csv(out / "results.csv")
df.loc[0, ["encoder_mm", "reference_mm"]] = df.loc[0, "target_mm"] - 11.694
df.loc[0, ["error_um", "pass"]] = (-11694.0, False)
df.to_csv(out / "results.csv", index=False)
start = time.monotonic()
try:
    done = subprocess.run([*rig, "report", str(out)], cwd=root, capture_output=True, text=True, timeout=60, check=False)
    print("exit", done.returncode, f"after {time.monotonic() - start:.1f} s")
except subprocess.TimeoutExpired:
    print(f"no answer after {time.monotonic() - start:.0f} s: hung")
