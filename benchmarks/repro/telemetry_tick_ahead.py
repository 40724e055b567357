"""Repro: a telemetry stream whose clock is 1.5 s ahead of the stage's. A tap rewrites every
frame's tick to tick + 15000 (CRC recomputed: valid frames, seq unbroken, ticks steady), so the
frame the rig takes for "500 ms after the move stopped" was sampled 1 s before the move stopped.
Expected: the rig sees frames stamped later than the stage's clock (SIM_CLOCK / MOVE_DONE_TIME
say where that is) and stops with one line and exit 3.
Seen: intermittent (the bench runs free at --speed max): in 1 of 6 tries exit 1, "spec fail", 25 of 30
rows scored against readings from mid-move and no word; in the others exit 3 on a TelemetryGap
("the trace from stage tick ... is no longer kept"), which names the wrong cause. Run it a few times."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from benchmarks.hostile_campaign import _telemetry_attack, clean_run  # noqa: E402
from rig.testing.hostile import frame_mangle  # noqa: E402


def ahead(frames):
    frames = frames.copy()
    frames["tick"] += 15000
    return frames


o = _telemetry_attack("ticks +15000", clean_run(), frame_mangle(ahead))
print(f"exit {o.rc}, silent wrong result: {o.silent_wrong} ({o.note}); last line: {o.last_line}")
