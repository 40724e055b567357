"""Cost per telemetry sample of the Rerun recording: batched send_columns vs one rr.log per sample.

A sample is one stage tick of one axis: position, target, profile, error and voltage,
five scalars. Both ways write run.rrd in a temporary directory and are timed up to
close(), when the file is complete. Median of several runs.

    python benchmarks/rerun_logging.py [--runs 3] [--batched 1000000] [--naive 10000]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import tempfile
import time

import numpy as np
import rerun as rr

from rig.recording import RunRecording


def signals(n: int) -> dict[str, np.ndarray]:
    profile = np.linspace(0.0, 10e-3, n)
    return dict(position_m=profile - 1e-6, target_m=np.full(n, 10e-3), profile_m=profile, voltage_v=np.sin(np.arange(n)))


def batched(directory: pathlib.Path, n: int) -> float:
    """Seconds per sample through RunRecording.log_telemetry (send_columns)."""
    data = signals(n)
    recording = RunRecording("save", directory, plan="benchmark")
    start = time.perf_counter()
    recording.log_telemetry("X", np.arange(n), **data, controller="smc-ft")
    recording.close()
    return (time.perf_counter() - start) / n


def naive(directory: pathlib.Path, n: int) -> float:
    """Seconds per sample with set_time + one rr.log per scalar, the way not to do it."""
    data = signals(n)
    directory.mkdir()
    rec = rr.RecordingStream("stagerig", recording_id=directory.name)
    rec.save(directory / "run.rrd")
    start = time.perf_counter()
    for i in range(n):
        rec.set_time("stage_time", duration=np.timedelta64(i * 102_000, "ns"))
        position, profile = data["position_m"][i], data["profile_m"][i]
        rec.log("telemetry/smc-ft/X/position", rr.Scalars(position * 1e3))
        rec.log("telemetry/smc-ft/X/target", rr.Scalars(data["target_m"][i] * 1e3))
        rec.log("telemetry/smc-ft/X/profile", rr.Scalars(profile * 1e3))
        rec.log("telemetry/smc-ft/X/error", rr.Scalars((profile - position) * 1e6))
        rec.log("telemetry/smc-ft/X/voltage", rr.Scalars(data["voltage_v"][i]))
    rec.disconnect()
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--batched", type=int, default=1_000_000, help="samples per batched run")
    parser.add_argument("--naive", type=int, default=10_000, help="samples per naive run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for label, fn, n in (("send_columns", batched, args.batched), ("rr.log per sample", naive, args.naive)):
            costs = [fn(pathlib.Path(tmp) / f"{fn.__name__}-{run}", n) for run in range(args.runs)]
            results[label] = statistics.median(costs)
            print(f"{label:18s}: {n:>9,} samples, {results[label] * 1e6:8.3f} us/sample median "
                  f"(runs: {', '.join(f'{c * 1e6:.3f}' for c in costs)})")
    ratio = results["rr.log per sample"] / results["send_columns"]
    rate = 1 / 102e-6  # one sample per stage tick per axis
    print(f"batching is {ratio:.0f}x cheaper; at {rate:,.0f} samples/s per axis that is "
          f"{results['send_columns'] * rate:.1%} vs {results['rr.log per sample'] * rate:.0%} of one core per axis")


if __name__ == "__main__":
    main()
