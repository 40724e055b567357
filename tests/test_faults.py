"""The rig under faults and bad input: CAN fuzz, telemetry fuzz, lost CAN frames,
emergency stop, targets beyond travel, a push by hand. (A dead stage: test_rig_e2e.)

The fuzzers are plain functions returning their counts, so benchmarks/faults.py can print
the table of a bigger campaign.
"""

from __future__ import annotations

import itertools
import time

import can
import numpy as np
import pytest

from drivers import (
    SOFT_LIMIT_M, AxisState, CommandRejected, ErrorCode, StageClient, StageFault, TargetOutOfRange, protocol,
)
from drivers.protocol.telemetry import TelemetryDecoder, encode_frames, wire_dtype
from plant_sim.bench.in_process import InProcessStage

from tests.conftest import rig, same_results, virtual_stage

TS = protocol.TICK_S
_channels = itertools.count()


def _surely_malformed(frame_id: int, data: bytes) -> bool:
    """Whether the stage must refuse this frame: a wrong length, an axis that does not exist
    or a target beyond travel. (Random frames that happen to be valid commands are not fuzz.)"""
    msg = protocol.COMMANDS.get(frame_id)
    if msg is None:
        return frame_id in protocol.COMMAND_RANGE  # an unassigned command ID: UNKNOWN_COMMAND
    if len(data) != msg.length:
        return True
    fields = msg.decode(data, decode_choices=False, scaling=True)
    if "axis" in fields and int(fields["axis"]) not in range(len(protocol.AXES)) and not (
            msg.name == "STOP" and int(fields["axis"]) == protocol.NO_AXIS):
        return True
    return msg.name == "MOVE" and abs(fields["target"]) > SOFT_LIMIT_M + 1e-3


def random_frames(rng, n: int) -> tuple[list[can.Message], int, int]:
    """n frames with IDs in and around the stage's, every DLC, random payloads: all either
    foreign (ignored) or malformed commands (to be nacked). Returns (frames, commands, foreign)."""
    out, commands, foreign = [], 0, 0
    while len(out) < n:
        frame_id = int(rng.integers(0, 0x140))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        if frame_id in protocol.COMMAND_RANGE or frame_id in protocol.COMMANDS:
            if not _surely_malformed(frame_id, data):
                continue
            commands += 1
        elif any(m.frame_id == frame_id for m in protocol.DATABASE.messages):
            continue  # the stage's own frames: another stage on the bus, not fuzz
        else:
            foreign += 1
        out.append(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
    return out, commands, foreign


def _settle(sim: InProcessStage, client: StageClient, seconds: float) -> None:
    start = client.ping()
    while client.ping() - start < seconds / TS:
        time.sleep(0.001)


def can_fuzz(n_frames: int = 10_000, seed: int = 1) -> dict:
    """Fuzz a simulated stage at full speed; returns the counts (and raises if it misbehaves)."""
    with virtual_stage("fuzz") as (sim, client, answers, fuzz_bus):
        client.move_and_wait("X", 1e-3)
        _settle(sim, client, 0.5)
        before = {a: client.status(a) for a in ("X", "Y")}
        rejected_before = sim.node.rejected
        frames, commands, foreign = random_frames(np.random.default_rng(seed), n_frames)
        for frame in frames:
            fuzz_bus.send(frame)
        deadline = time.monotonic() + 60
        while sim.node.rejected - rejected_before < commands and time.monotonic() < deadline:
            time.sleep(0.01)
        nacks = 0
        while (msg := answers.get_message(0.2)) is not None:
            if msg.arbitration_id == protocol.message("ACK").frame_id:
                nacks += protocol.decode(msg)[1]["code"] != ErrorCode.OK
        after = {a: client.status(a) for a in ("X", "Y")}
        done = client.move_and_wait("Y", -2e-3)
        _settle(sim, client, 0.5)
        landed_um = (sim.stage.reference_m("Y") + 2e-3) * 1e6
        alive = sim._thread.is_alive()
    return {"frames": n_frames, "malformed_commands": commands, "foreign": foreign, "nacks": nacks,
            "rejected": sim.node.rejected - rejected_before, "ignored": sim.node.ignored, "alive": alive,
            "moved_counts": {a: after[a].position_counts - before[a].position_counts for a in after},
            "states": {a: after[a].state for a in after}, "landed_um": landed_um, "done": done}


def test_can_fuzz_10000_frames_nacked_counted_and_the_stage_unmoved():
    r = can_fuzz(10_000)
    assert r["alive"]
    assert r["malformed_commands"] > 1000 and r["foreign"] > 1000
    assert r["rejected"] == r["malformed_commands"] == r["nacks"]  # every one nacked, and counted
    assert r["ignored"] >= r["foreign"]
    assert r["moved_counts"] == {"X": 0, "Y": 0}
    assert r["states"] == {"X": AxisState.IDLE, "Y": AxisState.IDLE}
    assert abs(r["landed_um"]) <= 2.0  # and a valid move right after still lands


def telemetry_fuzz(n_frames: int = 2000, seed: int = 2) -> dict:
    """A valid telemetry stream with garbage, truncated frames and bit flips mixed in, fed
    to the host's decoder in random chunks. Returns what was injected and what came out."""
    rng = np.random.default_rng(seed)
    ticks = np.arange(n_frames) * 49
    cols = {"tick": ticks}
    for axis in ("X", "Y"):
        cols |= {f"{axis}.target": np.full(n_frames, 1e-3), f"{axis}.profile": np.linspace(0, 1e-3, n_frames),
                 f"{axis}.reference": np.linspace(0, 1e-3, n_frames) + 1e-9, f"{axis}.encoder": np.arange(n_frames),
                 f"{axis}.voltage": rng.normal(0, 1, n_frames).astype(np.float32),
                 f"{axis}.sigma": np.zeros(n_frames, np.float32), f"{axis}.state": np.ones(n_frames, np.uint8)}
    size = wire_dtype().itemsize
    frames = encode_frames(cols, first_seq=0)
    stream, damaged, garbage = bytearray(), set(), 0
    kinds = {"garbage": 0, "truncated": 0, "bitflip": 0}
    for i in range(n_frames):
        frame = bytearray(frames[i * size:(i + 1) * size])
        roll = rng.random()
        if roll < 0.03:  # garbage before the frame
            junk = bytes(rng.integers(0, 256, int(rng.integers(1, 3 * size)), dtype=np.uint8))
            stream += junk
            garbage += len(junk)
            kinds["garbage"] += 1
        elif roll < 0.06:  # the frame cut short
            frame = frame[:int(rng.integers(1, size))]
            damaged.add(i)
            kinds["truncated"] += 1
        elif roll < 0.09:  # one bit flipped after the sync word
            bit = int(rng.integers(16, size * 8))
            frame[bit // 8] ^= 1 << (bit % 8)
            damaged.add(i)
            kinds["bitflip"] += 1
        stream += frame
    decoder = TelemetryDecoder()
    out, pos = [], 0
    while pos < len(stream):  # chunks of any size: frames split across reads
        step = int(rng.integers(1, 4 * size))
        out.append(decoder.feed(bytes(stream[pos:pos + step])))
        pos += step
    decoded = np.concatenate(out)
    return {"frames": n_frames, "injected": kinds, "damaged": damaged, "garbage_bytes": garbage,
            "decoded": decoded, "counters": decoder.counters, "expected": cols}


def test_telemetry_fuzz_accepts_no_corrupted_frame_and_counts_what_it_dropped():
    r = telemetry_fuzz()
    decoded, damaged = r["decoded"], r["damaged"]
    good = sorted(set(range(r["frames"])) - damaged)
    assert sum(r["injected"].values()) > 100
    # no corrupted frame is accepted: exactly the intact ones come out, bit for bit in value
    assert decoded["seq"].tolist() == good
    for axis in ("X", "Y"):
        assert np.array_equal(decoded[f"{axis}.encoder"], r["expected"][f"{axis}.encoder"][good])
        assert np.array_equal(decoded[f"{axis}.voltage"], r["expected"][f"{axis}.voltage"][good])
    # resynchronised within one frame: the frame right after any damage or garbage is there
    assert all(i + 1 in set(good) for i in damaged if i + 1 < r["frames"] and i + 1 not in damaged)
    # the counters match what was injected
    counters = r["counters"]
    assert counters.frames == len(good)
    assert counters.frames_lost == len(damaged) - sum(1 for i in damaged if i == r["frames"] - 1)
    assert counters.bytes_discarded >= r["garbage_bytes"]


def test_lost_can_frames_change_no_result(tmp_path):
    """1 % of CAN frames dropped both ways: the idempotent retries carry the plan through."""
    plan = ("random", "-o", "count=40", "--controller", "smc-ft", "--seed", "3", "--rerun", "off")
    clean, lossy = tmp_path / "clean", tmp_path / "lossy"
    assert rig("run", *plan, "--out", str(clean)).returncode == 0
    done = rig("run", *plan, "--out", str(lossy), "--plant-sim-arg=--drop-rate=0.01")
    assert done.returncode == 0, done.stderr
    import pandas as pd

    assert "--drop-rate" in (lossy / "run.json").read_text()
    same_results(pd.read_csv(lossy / "results.csv"), pd.read_csv(clean / "results.csv"))


@pytest.fixture
def bench():
    channel = f"faults-{next(_channels)}"
    with InProcessStage(channel=channel, seed=0) as sim:
        with StageClient(can.Bus(interface="virtual", channel=channel)) as client:
            yield sim, client


def estop_stopping_distance(sim, client) -> tuple[float, float]:
    """E-stop at full speed: (stage time until the axis stays within 0.5 um of where it
    comes to rest, the distance from the e-stop to there), from the stage's trace."""
    sim.call(lambda stage: stage.enable_trace(1))
    client.move("X", 20e-3)
    _settle(sim, client, 0.3)  # cruising at 24 mm/s
    client.estop()
    _settle(sim, client, 0.2)
    trace = sim.call(lambda stage: stage.take_trace())
    stopped = np.nonzero(trace["X.state"] == AxisState.ESTOP)[0][0]
    x = trace["X.reference"][stopped:]
    moving = np.nonzero(np.abs(x - x[-1]) > 0.5e-6)[0]
    settled = moving[-1] + 1 if moving.size else 0
    return settled * TS, abs(x[-1] - x[0])


def test_emergency_stop_halts_within_a_measured_bound(bench):
    sim, client = bench
    seconds, distance = estop_stopping_distance(sim, client)
    print(f"e-stop from 24 mm/s: still after {seconds * 1e3:.2f} ms of stage time, {distance * 1e6:.1f} um on")
    assert seconds < 20e-3 and distance < 30e-6  # measured: ~13 ms of bristle ringing, 5-20 um
    assert client.status("X").state == AxisState.ESTOP
    with pytest.raises(StageFault):
        client.wait_done("X", 1.0)
    with pytest.raises(CommandRejected):
        client.move("X", 0.0)
    client.clear("X")
    client.move_and_wait("X", 0.0)


def test_a_target_beyond_travel_is_refused_by_the_driver_and_by_the_firmware(bench):
    sim, client = bench
    sent_before = sim.node.rejected
    for target in (39.6e-3, -45e-3, float("nan"), float("inf")):
        with pytest.raises(TargetOutOfRange):
            client.move("X", target)
    assert sim.node.rejected == sent_before  # never sent
    client.travel_limits_m = (-1.0, 1.0)  # a driver told the wrong travel: the firmware still says no
    with pytest.raises(CommandRejected) as err:
        client.move("X", 45e-3)
    assert err.value.code == ErrorCode.BEYOND_TRAVEL
    assert client.status("X").position_counts == 0


def test_a_push_by_hand_is_reported_and_the_next_move_still_lands(bench):
    sim, client = bench
    client.move_and_wait("X", 2e-3)
    _settle(sim, client, 0.2)
    sim.call(lambda stage: stage.push("X", force_n=8.0, duration_s=0.03))
    deadline = time.monotonic() + 10
    while client.last_push("X") is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert client.last_push("X") is not None and client.last_push("X") > 10000 + 25  # reported, pushed +X
    assert client.status("X").state == AxisState.IDLE
    client.move_and_wait("X", 2e-3)
    _settle(sim, client, 0.5)
    assert abs(sim.stage.reference_m("X") - 2e-3) <= 2e-6

