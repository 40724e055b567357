"""The drivers against a plant-sim process over slcan on pseudo-ttys, through python-can's
stock slcan interface, with the telemetry on its own pty."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest
import serial

from drivers import AxisState, StageClient, TelemetryReader
from drivers.protocol import message
from drivers.protocol.telemetry import TelemetryDecoder
from plant_sim.bench.telemetry_port import TelemetryPort
from plant_sim.model import Stage
from rig.testing import plant_sim_process, wait_for

DWELL = 4902  # 500 ms of stage time


def open_client(port: str) -> StageClient:
    return StageClient.open(interface="slcan", channel=port, bitrate=1_000_000, sleep_after_open=0)


@pytest.mark.e2e
def test_the_endpoints_line(slcan_sim):
    assert slcan_sim["transport"] == "slcan" and len(slcan_sim["can"]) == 2
    assert all(p.startswith("/dev/pts/") for p in slcan_sim["can"] + [slcan_sim["telemetry"]])
    assert slcan_sim["seed"] == 0 and slcan_sim["speed"] == "max"


@pytest.mark.e2e
def test_move_both_axes_and_read_the_telemetry(slcan_sim):
    with open_client(slcan_sim["can"][0]) as client, TelemetryReader(slcan_sim["telemetry"]) as reader:
        client.set_telemetry_rate(49)
        x_seq, y_seq = client.move("X", 4e-3), client.move("Y", -6e-3)
        x, y = client.wait_done("X"), client.wait_done("Y")
        assert (x.seq, y.seq) == (x_seq, y_seq)
        for done, target in ((x, 4e-3), (y, -6e-3)):
            frame = reader.sample_at(done.tick + DWELL, timeout_s=10)
            assert done.tick + DWELL <= frame["tick"] < done.tick + DWELL + 49
            axis = done.axis
            assert abs(frame[f"{axis}.reference"] - target) < 3e-6
            assert abs(frame[f"{axis}.encoder"] - done.position_counts) <= 1
            assert frame[f"{axis}.target"] == pytest.approx(target, abs=1e-12)
            assert frame[f"{axis}.state"] == AxisState.IDLE
        batch = reader.read_batch(1.0)
        assert len(batch) > 100 and np.all(np.diff(batch["tick"]) == 49)
        c = reader.counters
        assert c.frames > 100 and c.crc_errors == 0 and c.frames_lost == 0
        client.set_telemetry_rate(0)
    # the first moves started from rest at power-up: exactly what the bare stage does
    for done, target in ((x, 4e-3), (y, -6e-3)):
        bare = Stage(seed=0)
        bare.move(done.axis, round(target / 0.2e-6) * 0.2e-6)
        want = bare.run_until_done(done.axis)
        assert (done.position_counts, done.settle_ticks, done.fine_tune_loops) == \
               (want.position_counts, want.settle_ticks, want.fine_tune_loops)


@pytest.mark.e2e
def test_a_second_port_sees_the_traffic(slcan_sim):
    monitor = can.Bus(interface="slcan", channel=slcan_sim["can"][1], bitrate=1_000_000, sleep_after_open=0)
    try:
        with open_client(slcan_sim["can"][0]) as client:
            seq = client.move("X", 1e-3)
            client.wait_done("X")
        seen = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and message("MOVE_DONE_TIME").frame_id not in seen:
            msg = monitor.recv(0.5)
            if msg is not None:
                seen.append(msg.arbitration_id)
        for name in ("MOVE", "ACK", "MOVE_DONE", "MOVE_DONE_TIME"):
            assert message(name).frame_id in seen
        assert seq >= 0
    finally:
        monitor.shutdown()


@pytest.mark.e2e
def test_the_adapter_speaks_lawicel(slcan_sim):
    with serial.Serial(slcan_sim["can"][1], timeout=1) as port:
        port.write(b"V\r")  # its answer comes after whatever the adapter still had for the last host on this port
        assert port.read_until(b"V1013\r").endswith(b"V1013\r")
        def ask(command: bytes) -> bytes:
            """The adapter's answer, past any frame from the bus meanwhile."""
            port.write(command + b"\r")
            while True:
                out = port.read(1)
                while out[-1:] not in (b"\r", b"\a"):
                    out += port.read(1)
                if not out.startswith(b"t"):
                    return out
        assert ask(b"C") == b"\r"
        assert ask(b"V") == b"V1013\r" and ask(b"N") == b"N0002\r" and ask(b"F") == b"F00\r"
        assert ask(b"t0208" + b"00" * 8) == b"\a"  # channel closed
        assert ask(b"S8") == b"\r" and ask(b"O") == b"\r" and ask(b"O") == b"\a"
        assert ask(b"t02" + b"zz") == b"\a" and ask(b"bogus") == b"\a"
        assert ask(b"t0430") == b"z\r"  # a 0-byte PING goes on the bus (the stage nacks it there)
        assert ask(b"t0431AA") == b"z\r" and ask(b"t0439AA") == b"\a"
        assert ask(b"C") == b"\r"


@pytest.mark.e2e
def test_telemetry_nobody_reads_is_dropped_and_never_blocks_the_stage():
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "1", "--speed", "max") as endpoints:
        with open_client(endpoints["can"][0]) as client, serial.Serial(endpoints["telemetry"], timeout=0) as port:
            client.set_telemetry_rate(1)
            ticks, unread_since = [client.ping()], time.monotonic()

            def answered_20_pings_and_ran() -> bool:  # for longer than plant-sim waits for a reader (1 s)
                ticks.append(client.ping())
                return len(ticks) > 20 and ticks[-1] > ticks[0] and time.monotonic() - unread_since > 1.5

            wait_for(answered_20_pings_and_ran, 10, "20 answers and the stage clock going on", poll_s=0.02)
            assert all(b >= a for a, b in zip(ticks, ticks[1:]))  # the stage keeps answering, its clock going
            decoder = TelemetryDecoder()
            deadline = time.monotonic() + 10
            while decoder.counters.frames_lost == 0 and time.monotonic() < deadline:
                decoder.feed(port.read(1 << 16))
            assert decoder.counters.frames > 0 and decoder.counters.frames_lost > 0  # the gap shows in the sequence
            assert decoder.counters.crc_errors == 0
            client.set_telemetry_rate(0)


@pytest.mark.e2e
def test_a_trace_of_every_tick_arrives_whole_at_max_speed(slcan_sim):
    with open_client(slcan_sim["can"][0]) as client, TelemetryReader(slcan_sim["telemetry"]) as reader:
        client.set_telemetry_rate(1)
        start = client.ping()
        done = client.move_and_wait("X", -2e-3)
        end = done.tick + 20 * DWELL  # 10 s of the idle stage, at up to 1000x: frames faster than any reader
        reader.sample_at(end, timeout_s=30)
        client.set_telemetry_rate(0)
        frames = reader.read_batch(1.0)
        ticks = frames["tick"][(frames["tick"] >= start) & (frames["tick"] <= end)]
        assert len(ticks) == end - start + 1 and np.all(np.diff(ticks) == 1)
        assert reader.counters.frames_lost == 0 and reader.counters.crc_errors == 0


def test_the_telemetry_port_holds_the_stage_only_past_its_high_water_mark():
    stage = Stage()
    stage.enable_trace(1, buffer_rows=1000)
    stage.run(1000)
    rows = stage.take_trace()
    port = TelemetryPort(stage.axis_names, grace_s=0.1)
    sent = 0

    def send(now):
        nonlocal sent
        port.send(rows, now)
        sent += len(rows["tick"])

    try:
        with serial.Serial(port.path, timeout=0.01) as reader:  # a reader that does not read yet
            send(0.0)  # the pty takes a few KiB, the rest waits
            assert 0 < len(port.port.backlog) < port.high_water and not port.holding(0.05)
            while len(port.port.backlog) <= port.high_water:
                send(0.0)
            assert port.holding(0.05)  # a reader that took something 50 ms ago is waited for
            assert not port.holding(0.2)  # one that took nothing for longer than the grace is gone
            assert port.dropped_frames == 0
            while port.dropped_frames == 0:
                send(0.3)
            assert len(port.port.backlog) <= port.port.backlog_limit
            decoder = TelemetryDecoder(stage.axis_names)  # what was kept is whole frames
            while port.port.backlog or reader.in_waiting:
                port.flush(1.0)
                decoder.feed(reader.read(1 << 16))
        assert decoder.counters.crc_errors == 0 and decoder.counters.bytes_discarded == 0
        assert decoder.counters.frames + port.dropped_frames == sent
    finally:
        port.close()


def test_the_slcan_transport_wakes_when_the_telemetry_pty_has_room_and_not_before():
    """plant-sim waits on the CAN ports and, while telemetry waits in its backlog, on the
    telemetry pty's room too: it hands the next piece on as soon as the reader took the last."""
    from plant_sim.bench.transports import SlcanTransport

    transport, port = SlcanTransport(ports=1), TelemetryPort()
    try:
        with serial.Serial(port.path, timeout=0.01) as reader:
            while True:  # fill the pty: nobody reads it yet (the kernel moves what it took on to the reader's
                while port.port.write(b"\x00" * 4096):  # side a little later, which makes room once more)
                    pass
                time.sleep(0.05)
                if not port.port.write(b"\x00" * 4096):
                    break
            started = time.monotonic()
            assert transport.receive(0.3, writable=port.port.fileno()) == []
            assert time.monotonic() - started >= 0.25  # full: no room, no wake (the CAN ports are quiet)
            reader.read(1 << 16)  # the reader takes what waits
            started = time.monotonic()
            assert transport.receive(5.0, writable=port.port.fileno()) == []
            assert time.monotonic() - started < 2.0  # room: awake long before the wait is over
    finally:
        transport.close()
        port.close()
