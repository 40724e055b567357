"""A move commanded with python-can and cantools alone, as docs/protocol.md tells a
client writer: no project code in the test body (plant-sim runs as a process)."""

from __future__ import annotations

import time

import can
import cantools

from tests.conftest import ROOT, plant_sim


def test_a_move_with_python_can_and_cantools_only():
    with plant_sim("--transport", "slcan", "--slcan-ports", "1", "--speed", "max") as endpoints:
        db = cantools.database.load_file(ROOT / "drivers/protocol/stage.dbc")
        bus = can.Bus(interface="slcan", channel=endpoints["can"][0], bitrate=1_000_000, sleep_after_open=0)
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

            send("MOVE", axis="X", seq=1, target=0.005)  # 5 mm
            assert receive("ACK", command=0x020, seq=1)["code"] == 0
            done = receive("MOVE_DONE", seq=1)
            timing = receive("MOVE_DONE_TIME", seq_low=1)
            assert abs(done["position"] - 0.005) < 2e-6 and done["stopped"] == 0
            assert timing["settle_ticks"] > 0

            send("STATUS_REQUEST", axis="X", seq=2)
            status = receive("STATUS", axis=0)
            assert status["state"] == 0 and status["position"] == done["position"]
            assert receive("ACK", command=0x042, seq=2)["code"] == 0

            send("MOVE", axis="X", seq=3, target=0.045)  # beyond travel: refused
            assert receive("ACK", command=0x020, seq=3)["code"] == 2
        finally:
            bus.shutdown()
