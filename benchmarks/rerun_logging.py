"""What the Rerun recording costs.

1. A whole small fig11 run (`rig run fig11 -o max_multiple=K --controller smc,smc-ft`,
   1000 targets per axis and controller for K = 1) with every Nth landing at every tick
   (`-o landing_trace=N`: 1 every landing, the default; 0 none): wall time and CPU time
   (rig and plant-sim), the telemetry frames the recording got and run.rrd's size. The
   configurations take turns, so a machine that gets busier in between slows them
   alike; medians of --plan-runs.
2. (--micro) Cost per telemetry sample: batched send_columns vs one rr.log per sample.
   A sample is one stage tick of one axis, five scalars; both ways write run.rrd in a
   temporary directory and are timed up to close(), when the file is complete.

    python benchmarks/rerun_logging.py [--landing-trace 0,1] [--controller smc,smc-ft] [--max-multiple 1] [--plan-runs 1]
    python benchmarks/rerun_logging.py --micro [--runs 3] [--batched 1000000] [--naive 10000]
"""

from __future__ import annotations

import argparse
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import rerun as rr

from drivers.protocol import TICK_S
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


def telemetry_rows(path: pathlib.Path) -> int:
    from rerun.chunk import RrdReader

    return sum(chunk.num_rows for chunk in RrdReader(path).store().stream()
               if chunk.entity_path.endswith("/X/position") and not chunk.is_static)


def plan_run(directory: pathlib.Path, every: int, max_multiple: int, controllers: str) -> tuple[float, float, int, int]:
    """(wall s, CPU s of rig and plant-sim, telemetry frames recorded, run.rrd bytes) of one fig11 run."""
    cmd = [sys.executable, "-m", "rig.cli", "run", "fig11", "-o", f"max_multiple={max_multiple}",
           "--controller", controllers, "-o", f"landing_trace={every}", "--out", str(directory)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip().splitlines()[-3:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if not (directory / "summary.json").exists():
        raise RuntimeError(f"{' '.join(cmd)} left no summary.json")
    return wall, cpu, telemetry_rows(directory / "run.rrd"), (directory / "run.rrd").stat().st_size


def plan_benchmark(args) -> None:
    settings = [int(n) for n in args.landing_trace.split(",")]
    found: dict[int, list[tuple[float, float, int, int]]] = {n: [] for n in settings}
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.plan_runs):
            for every in settings:  # taking turns
                for attempt in range(3):  # a run the stage failed is not a time: run it again
                    directory = pathlib.Path(tmp) / f"{every}-{run}-{attempt}"
                    try:
                        found[every].append(plan_run(directory, every, args.max_multiple, args.controller))
                        break
                    except RuntimeError as err:
                        print(f"  (run again) {err}", file=sys.stderr)
                    finally:
                        (directory / "run.rrd").unlink(missing_ok=True)
    base_wall = statistics.median(run[0] for run in found[settings[0]])
    base_cpu = statistics.median(run[1] for run in found[settings[0]])
    print(f"rig run fig11 -o max_multiple={args.max_multiple} --controller {args.controller}, "
          f"medians of {args.plan_runs}:")
    for every, runs in found.items():
        wall, cpu, frames, size = (statistics.median(run[i] for run in runs) for i in range(4))
        print(f"  -o landing_trace={every:<4d}: wall {wall:6.1f} s ({wall / base_wall:5.2f}x), "
              f"CPU {cpu:6.1f} s ({cpu / base_cpu:5.2f}x), {frames:,.0f} telemetry frames recorded, "
              f"run.rrd {size / 1e6:,.0f} MB (walls: {', '.join(f'{run[0]:.1f}' for run in runs)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--landing-trace", default="0,1", help="landing_trace settings, the first is the baseline")
    parser.add_argument("--controller", default="smc,smc-ft")
    parser.add_argument("--max-multiple", type=int, default=1)
    parser.add_argument("--plan-runs", type=int, default=1)
    parser.add_argument("--micro", action="store_true", help="the per-sample cost instead")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--batched", type=int, default=1_000_000, help="samples per batched run")
    parser.add_argument("--naive", type=int, default=10_000, help="samples per naive run")
    args = parser.parse_args()
    if not args.micro:
        plan_benchmark(args)
        return
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for label, fn, n in (("send_columns", batched, args.batched), ("rr.log per sample", naive, args.naive)):
            costs = [fn(pathlib.Path(tmp) / f"{fn.__name__}-{run}", n) for run in range(args.runs)]
            results[label] = statistics.median(costs)
            print(f"{label:18s}: {n:>9,} samples, {results[label] * 1e6:8.3f} us/sample median "
                  f"(runs: {', '.join(f'{c * 1e6:.3f}' for c in costs)})")
    ratio = results["rr.log per sample"] / results["send_columns"]
    rate = 1 / TICK_S  # one sample per stage tick per axis
    print(f"batching is {ratio:.0f}x cheaper; at {rate:,.0f} samples/s per axis that is "
          f"{results['send_columns'] * rate:.1%} vs {results['rr.log per sample'] * rate:.0%} of one core per axis")


if __name__ == "__main__":
    main()
