"""Repro: two telemetry streams on one port. A tap between plant-sim's telemetry pty and the rig
adds, after every frame, a valid frame (good sync, length, CRC) whose reference reads 10 um off:
(a) with the same seq and tick as the real one, (b) with a seq of its own and its tick half an
overview period later (another stage's UART on the same port).
Expected: the rig sees a seq repeated with other contents, or seq running in two interleaved
series, stops with one line ("the telemetry cannot be trusted") and exit 3.
Seen: exit 1, "spec fail", ~20 of 30 rows scored against the second stream's reference and no
word about it (the decoder takes a seq that goes back as a restart and counts nothing)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from benchmarks.hostile_campaign import _telemetry_attack, clean_run  # noqa: E402
from rig.testing.hostile import frame_mangle, twin_frames  # noqa: E402

clean = clean_run()
for label, change in (("same seq and tick", twin_frames(10e-6)),
                      ("own seq, tick +245", twin_frames(10e-6, seq_offset=7_000_000, tick_offset=245))):
    o = _telemetry_attack(label, clean, frame_mangle(change))
    print(f"{label}: exit {o.rc}, silent wrong result: {o.silent_wrong} ({o.note}); last line: {o.last_line}")
