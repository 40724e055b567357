"""Repro: another host on the bus sends STOP (all axes) in the middle of `rig run random`.
Expected: the rig notices the move it did not stop (MOVE_DONE stopped=1) and stops with one
line and exit 3. Seen: the stopped target is scored as a failure (error ~ -11.7 mm), the
verdict is `fail` (exit 1 would say "a spec limit did not hold"), and the rig then hangs drawing
the error histogram (see far_miss_report.py)."""
import random
import sys
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from rig.testing.hostile import (
    PLAN,
    Intruder,
    bench,
    finish,
    rows_written,
    start_rig,
    station_file,
    tempdir,
    wait_rows,
)

tmp = tempdir()
with bench() as ep:
    st = station_file(tmp, ep["can"][0], ep["telemetry"])
    intruder = Intruder(ep["can"][1])
    out = tmp / "run"
    proc = start_rig("run", *PLAN, "-o", "count=30", "--station", str(st), "--out", str(out))
    wait_rows(out, 5, proc)
    t0 = time.monotonic()
    left = [3]

    def stop(move):  # the moment the rig's MOVE is on the bus: that move is cut short
        if left[0] > 0:
            left[0] -= 1
            intruder.send("STOP", axis=255, seq=random.randrange(1 << 16))
    intruder.on_move = stop
    rc, text, hung = finish(proc, 90)
    print(f"exit {rc} after {time.monotonic() - t0:.1f} s, hung={hung}, rows={rows_written(out)}")
    print(text[-1500:])
    intruder.close()

df = pd.read_csv(out / "results.csv")
print(df[df["error_um"].abs() > 100].to_string())
