"""CAN round trips, telemetry decoding and the simulator's speed with the drivers attached.

    python benchmarks/can_roundtrip.py [--runs 5]

- command-to-ack round trips per second: StageClient against `plant-sim --speed max`
  over slcan on a pty (python-can's stock slcan interface), and against the simulated
  stage on python-can's virtual bus in this process;
- telemetry frames decoded per second (TelemetryDecoder, 64 KiB reads of a stage trace);
- real-time factor (stage time of the moves / wall time) of the same move sequence:
  plant-sim --speed max driven over slcan with the telemetry read at the rig's rate, vs
  the bare Stage, and the wall time per move that the drivers add (the host's answer to
  each MOVE_DONE, the transport, the server). Goals: >= 3000 round trips/s over slcan,
  >= 500,000 frames/s, >= 80 %.
Medians of --runs runs (the machine is shared and noisy).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers import StageClient, TelemetryReader  # noqa: E402
from drivers.protocol.telemetry import TelemetryDecoder, encode_frames  # noqa: E402
from plant_sim.bench.in_process import InProcessStage  # noqa: E402
from plant_sim.model import TS, Stage  # noqa: E402
from test_plans.targets import random_targets  # noqa: E402

RIG_TELEMETRY_DIVIDER = 490  # rig/runner.py: 20 Hz of stage time while a plan runs


class PlantSim:
    def __init__(self, *args: str):
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen([sys.executable, "-m", "plant_sim.bench.cli", *args], stdout=subprocess.PIPE,
                                     text=True, env=env, cwd=ROOT)
        self.endpoints = json.loads(self.proc.stdout.readline())

    def client(self) -> StageClient:
        return StageClient.open(interface="slcan", channel=self.endpoints["can"][0], bitrate=1_000_000,
                                sleep_after_open=0)

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(10)


def round_trips(client: StageClient, n: int) -> float:
    client.ping()
    start = time.perf_counter()
    for _ in range(n):
        client.set_status_rate(0)  # a command that changes nothing: ACK round trip
    return n / (time.perf_counter() - start)


def decode_rate(frames: int = 200_000, chunk: int = 1 << 16) -> float:
    stage = Stage(seed=0)
    stage.enable_trace(1, buffer_rows=frames)
    stage.move("X", 20e-3)
    stage.move("Y", -20e-3)
    stage.run(frames)
    data = encode_frames(stage.take_trace(), 0)
    decoder = TelemetryDecoder()
    start = time.perf_counter()
    for i in range(0, len(data), chunk):
        decoder.feed(data[i:i + chunk])
    elapsed = time.perf_counter() - start
    assert decoder.counters.frames == frames and decoder.counters.crc_errors == 0
    return frames / elapsed


def targets(count: int = 40) -> list[float]:
    """The first of Table III's random targets (+-38 mm), to the encoder count."""
    return [round(t / 0.2e-6) * 0.2e-6 for t in random_targets(count)]


def bare_rtf(moves: list[float]) -> tuple[float, float]:
    """(real-time factor, wall seconds) of the moves on the Stage itself."""
    stage = Stage(seed=0)
    stage.run(1)
    ticks, start = 0, time.perf_counter()
    for target in moves:
        ticks += stage.move_and_wait("X", target).settle_ticks
    wall = time.perf_counter() - start
    return ticks * TS / wall, wall


def attached_rtf(moves: list[float], divider: int) -> tuple[float, float, object]:
    """(real-time factor, wall seconds, telemetry counters) of the moves through plant-sim."""
    sim = PlantSim("--transport", "slcan", "--slcan-ports", "1", "--speed", "max")
    try:
        with sim.client() as client, TelemetryReader(sim.endpoints["telemetry"]) as reader:
            client.set_telemetry_rate(divider)
            client.ping()
            ticks, start = 0, time.perf_counter()
            for target in moves:
                ticks += client.move_and_wait("X", target).settle_ticks
            wall = time.perf_counter() - start
            client.set_telemetry_rate(0)
            return ticks * TS / wall, wall, reader.counters
    finally:
        sim.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--round-trips", type=int, default=2000)
    args = parser.parse_args()
    median = statistics.median

    sim = PlantSim("--transport", "slcan", "--slcan-ports", "2", "--speed", "max")
    try:
        with sim.client() as client:
            slcan = [round_trips(client, args.round_trips) for _ in range(args.runs)]
    finally:
        sim.stop()
    print(f"slcan on a pty, plant-sim --speed max: {median(slcan):,.0f} command-to-ack round trips/s "
          f"(runs: {', '.join(f'{r:,.0f}' for r in slcan)}; goal >= 3,000)")

    with InProcessStage(channel="benchmark", seed=0):
        with StageClient.open(interface="virtual", channel="benchmark") as client:
            virtual = [round_trips(client, args.round_trips // 2) for _ in range(args.runs)]
    print(f"virtual bus, simulated stage in this process: {median(virtual):,.0f} round trips/s "
          f"(runs: {', '.join(f'{r:,.0f}' for r in virtual)})")

    decoded = [decode_rate() for _ in range(args.runs)]
    print(f"telemetry decoding: {median(decoded):,.0f} frames/s "
          f"(runs: {', '.join(f'{r:,.0f}' for r in decoded)}; goal >= 500,000)")

    moves = targets()
    for divider in (RIG_TELEMETRY_DIVIDER, 49):
        bare, attached, counters = [], [], None
        for _ in range(args.runs):
            bare.append(bare_rtf(moves))
            *run, counters = attached_rtf(moves, divider)
            attached.append(run)
        rtf_bare, rtf_attached = median(r for r, _ in bare), median(r for r, _ in attached)
        per_move = (median(w for _, w in attached) - median(w for _, w in bare)) / len(moves)
        print(f"real-time factor, {len(moves)} moves of X (Table III targets), telemetry every {divider} ticks read by "
              f"TelemetryReader: bare Stage {rtf_bare:.0f}x, plant-sim --speed max with the drivers "
              f"{rtf_attached:.0f}x = {rtf_attached / rtf_bare:.0%} (goal >= 80 %; {per_move * 1e6:.0f} us of wall time "
              f"per move beyond the bare Stage's; last run's telemetry: {counters.frames} frames, "
              f"{counters.frames_lost} lost)")

if __name__ == "__main__":
    main()
