"""The CAN protocol: stage.dbc loads, every message round-trips, and the enums derived
from it are the simulated firmware's."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from drivers import protocol
from drivers.protocol import DATABASE
from plant_sim import model as sim


def test_the_dbc_is_classic_can_with_11_bit_ids_and_8_byte_frames():
    assert DATABASE.buses[0].baudrate == 1_000_000
    ids = [m.frame_id for m in DATABASE.messages]
    assert len(set(ids)) == len(ids)
    for m in DATABASE.messages:
        assert m.length == 8 and not m.is_extended_frame and m.frame_id < 0x800 and not m.is_fd
    assert {m.name for m in DATABASE.messages} >= {
        "MOVE", "PROFILE", "CONTROLLER", "SMC_PARAM", "PID_PARAM", "STOP", "ESTOP", "CLEAR", "SET_ZERO", "PING",
        "PONG", "OPEN_LOOP", "TELEMETRY_RATE", "STATUS_RATE", "STATUS", "STATUS_CLOCK", "MOVE_DONE",
        "MOVE_DONE_TIME", "ACK"}


def test_cantools_dump_reads_it():
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", "drivers/protocol/stage.dbc"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "MOVE_DONE_TIME" in out.stdout and "settle_ticks" in out.stdout


def _extreme_values(msg, rng):
    """Raw values for every signal: its minimum, maximum or a random one in range."""
    out = {}
    for sig in msg.signals:
        if sig.is_float:
            out[sig.name] = float(np.float32(rng.normal() * 1e3))
            continue
        lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
        hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
        out[sig.name] = int(rng.choice([lo, hi, int(rng.integers(lo, hi, endpoint=True))]))
    return out


@pytest.mark.parametrize("name", [m.name for m in DATABASE.messages])
def test_every_message_round_trips(name):
    rng = np.random.default_rng(list(name.encode()))
    for _ in range(20):
        values = _extreme_values(protocol.message(name), rng)
        frame = protocol.encode(name, scaling=False, **values)
        assert len(frame.data) == 8 and not frame.is_extended_id
        message, decoded = protocol.decode(frame)
        assert message.name == name and decoded == pytest.approx(values)


def test_physical_values_scale_as_documented():
    frame = protocol.encode("MOVE", axis="Y", seq=513, target=5e-3)
    assert bytes(frame.data) == bytes([1, 1, 2]) + (25_000).to_bytes(4, "little", signed=True) + b"\0"
    _, f = protocol.decode(protocol.encode("OPEN_LOOP", axis="X", seq=1, volts=-12.0, ticks=3))
    assert f["volts"] == -12_000 and f["ticks"] == 3
    _, f = protocol.decode(protocol.encode("PROFILE", axis="X", seq=1, accel=0.5, vmax=24e-3))
    assert f["accel"] == 5000 and f["vmax"] == 2_400_000
    assert protocol.COUNT_M == pytest.approx(0.2e-6) and protocol.TICK_S == sim.TS


def test_the_enums_are_the_firmwares():
    assert {s.name: s.value for s in protocol.AxisState} == {s.name: s.value for s in sim.AxisState}
    assert {f.name: f.value for f in protocol.Fault} == {f.name: f.value for f in sim.Fault if f.value}
    codes = {c.name: c.value for c in protocol.ErrorCode}
    assert codes.pop("OK") == 0
    assert codes == {c.name: c.value for c in sim.RejectCode}
    assert protocol.AXES == sim.AXIS_NAMES
    from plant_sim.model.axis_state import CONTROLLER_NAMES
    assert protocol.CONTROLLERS == {k: int(v) for k, v in CONTROLLER_NAMES.items()}


def test_the_drivers_do_not_import_the_simulator():
    code = "import sys, drivers; assert not any(m.startswith('plant_sim') for m in sys.modules), sys.modules.keys()"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
