"""A move commanded with python-can and cantools alone, as docs/protocol.md tells a
client writer: no project code in the test body (plant-sim runs as a process)."""

from __future__ import annotations

import random
import time

import can
import cantools
import pytest

from rig.testing import ROOT, plant_sim_process

pytestmark = pytest.mark.e2e  # plant-sim runs as a process


def the_documented_example(channel: str, target: float) -> None:
    db = cantools.database.load_file(ROOT / "drivers/protocol/stage.dbc")
    bus = can.Bus(interface="slcan", channel=channel, bitrate=1_000_000, sleep_after_open=0)
    try:
        def send(name, **signals):
            msg = db.get_message_by_name(name)
            bus.send(can.Message(arbitration_id=msg.frame_id, data=msg.encode(signals), is_extended_id=False))

        def receive(name, timeout=10.0, **match):
            wanted = db.get_message_by_name(name)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                frame = bus.recv(0.5)
                if frame is not None and frame.arbitration_id == wanted.frame_id:
                    signals = db.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
                    if all(signals[k] == v for k, v in match.items()):
                        return signals
            raise AssertionError(f"no {name} {match}")

        seq = random.randrange(1 << 16)
        send("MOVE", axis="X", seq=seq, target=target)
        assert receive("ACK", command=0x020, seq=seq)["code"] == 0
        done = receive("MOVE_DONE", seq=seq)
        timing = receive("MOVE_DONE_TIME", seq_low=seq & 0xFF)
        assert abs(done["position"] - target) < 2e-6 and done["stopped"] == 0 and done["aborted"] == 0
        assert timing["settle_ticks"] > 0

        seq = (seq + 1) & 0xFFFF
        send("STATUS_REQUEST", axis="X", seq=seq)
        status = receive("STATUS", axis=0)
        assert status["state"] == 0 and status["position"] == done["position"]
        assert receive("ACK", command=0x042, seq=seq)["code"] == 0

        seq = (seq + 1) & 0xFFFF
        send("MOVE", axis="X", seq=seq, target=0.045)  # beyond travel: refused
        assert receive("ACK", command=0x020, seq=seq)["code"] == 2
    finally:
        bus.shutdown()


def test_a_move_with_python_can_and_cantools_only():
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "1", "--speed", "max") as endpoints:
        the_documented_example(endpoints["can"][0], 0.005)  # 5 mm
        the_documented_example(endpoints["can"][0], -0.003)  # a second run of the script: a move again
