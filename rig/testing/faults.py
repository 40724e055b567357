"""Fault injectors, plain functions returning their counts (tests/test_faults.py asserts on
them; benchmarks/faults.py prints the table of a bigger campaign): CAN fuzz on a simulated
stage, a damaged telemetry stream through the host's decoder, and the e-stop's stopping
distance."""

from __future__ import annotations

import contextlib
from typing import cast

import can
import numpy as np

from drivers import SOFT_LIMIT_M, AxisState, ErrorCode, StageClient, protocol
from drivers.protocol.telemetry import TelemetryDecoder, encode_frames, wire_dtype

from ..lockstep import LockstepClock
from .virtual import InProcessStage, virtual_stage
from .waiting import wait_for

TS = protocol.TICK_S


def surely_malformed(frame_id: int, data: bytes) -> bool:
    """Whether the stage must refuse this frame: a wrong length, an axis that does not exist
    or a target beyond travel. (Random frames that happen to be valid commands are not fuzz.)"""
    msg = protocol.COMMANDS.get(frame_id)
    if msg is None:
        return frame_id in protocol.COMMAND_RANGE  # an unassigned command ID: UNKNOWN_COMMAND
    if len(data) != msg.length:
        return True
    fields = cast(dict[str, float], msg.decode(data, decode_choices=False, scaling=True))
    if "axis" in fields and int(fields["axis"]) not in range(len(protocol.AXES)) and not (
            msg.name == "STOP" and int(fields["axis"]) == protocol.NO_AXIS):
        return True
    return msg.name == "MOVE" and abs(fields["target"]) > SOFT_LIMIT_M + 1e-3


def random_frames(rng, n: int) -> tuple[list[can.Message], int, int]:
    """n frames with IDs in and around the stage's, every DLC, random payloads: all either
    foreign (ignored) or malformed commands (to be nacked). Returns (frames, commands, foreign)."""
    out: list[can.Message] = []
    commands = foreign = 0
    while len(out) < n:
        frame_id = int(rng.integers(0, 0x140))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        if frame_id in protocol.COMMAND_RANGE or frame_id in protocol.COMMANDS:
            if not surely_malformed(frame_id, data):
                continue
            commands += 1
        elif any(m.frame_id == frame_id for m in protocol.DATABASE.messages):
            continue  # the stage's own frames: another stage on the bus, not fuzz
        else:
            foreign += 1
        out.append(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
    return out, commands, foreign


def run_stage_for(client: StageClient, seconds: float, timeout_s: float = 60.0) -> None:
    """Wait until the stage's clock (PING) has run `seconds` of stage time."""
    start = client.ping()
    wait_for(lambda: client.ping() - start >= seconds / TS, timeout_s, f"{seconds:g} s of stage time", poll_s=0.001)


def server_answers(sim: InProcessStage, timeout_s: float = 10.0) -> bool:
    """Whether the simulator's server thread still runs: it answers a call."""
    try:
        return sim.call(lambda stage: True, timeout_s)
    except TimeoutError:
        return False


def can_fuzz(n_frames: int = 10_000, seed: int = 1) -> dict:
    """Fuzz a simulated stage at full speed; returns the counts (and raises if it misbehaves)."""
    with virtual_stage("fuzz") as (sim, client, answers, fuzz_bus):
        client.move_and_wait("X", 1e-3)
        run_stage_for(client, 0.5)
        before = {a: client.status(a) for a in ("X", "Y")}
        rejected_before = sim.node.rejected
        frames, commands, foreign = random_frames(np.random.default_rng(seed), n_frames)
        for frame in frames:
            fuzz_bus.send(frame)
        with contextlib.suppress(TimeoutError):  # the counts below then say what is missing
            wait_for(lambda: sim.node.rejected - rejected_before >= commands, 60, "every malformed command rejected")
        nacks = 0
        while (msg := answers.get_message(0.2)) is not None:
            if msg.arbitration_id == protocol.message("ACK").frame_id:
                nacks += protocol.decode(msg)[1]["code"] != ErrorCode.OK
        after = {a: client.status(a) for a in ("X", "Y")}
        done = client.move_and_wait("Y", -2e-3)
        run_stage_for(client, 0.5)
        landed_um = (sim.stage.reference_m("Y") + 2e-3) * 1e6
        alive = server_answers(sim)
    return {"frames": n_frames, "malformed_commands": commands, "foreign": foreign, "nacks": nacks,
            "rejected": sim.node.rejected - rejected_before, "ignored": sim.node.ignored, "alive": alive,
            "moved_counts": {a: after[a].position_counts - before[a].position_counts for a in after},
            "states": {a: after[a].state for a in after}, "landed_um": landed_um, "done": done}


def telemetry_fuzz(n_frames: int = 2000, seed: int = 2) -> dict:
    """A valid telemetry stream with garbage, truncated frames and bit flips mixed in, fed
    to the host's decoder in random chunks. Returns what was injected and what came out."""
    rng = np.random.default_rng(seed)
    ticks = np.arange(n_frames) * 49
    cols: dict[str, np.ndarray] = {"tick": ticks}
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


def estop_stopping_distance(sim: InProcessStage, client: StageClient) -> tuple[float, float]:
    """E-stop at full speed: (stage time until the axis stays within 0.5 um of where it
    comes to rest, the distance from the e-stop to there), from the stage's trace."""
    sim.call(lambda stage: stage.enable_trace(1))
    clock = LockstepClock(client)  # the e-stop lands mid-move however slow the host (free running, a
    clock.run_to_trace_row(0)  # busy host could find the move over): the clock held where it is
    client.move("X", 20e-3)
    clock.run_to_trace_row(clock.tick + round(0.3 / TS))  # cruising at 24 mm/s
    client.estop()
    clock.run_to_trace_row(clock.tick + round(0.2 / TS))
    clock.release()
    trace = sim.call(lambda stage: stage.take_trace())
    stopped = np.nonzero(trace["X.state"] == AxisState.ESTOP)[0][0]
    x = trace["X.reference"][stopped:]
    moving = np.nonzero(np.abs(x - x[-1]) > 0.5e-6)[0]
    settled = moving[-1] + 1 if moving.size else 0
    return settled * TS, abs(x[-1] - x[0])
