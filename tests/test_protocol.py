"""The CAN protocol: stage.dbc loads, every message round-trips, and the enums declared
for it (drivers/protocol/vocabulary.py) are its value tables."""

from __future__ import annotations

import subprocess
import sys

import can
import numpy as np
import pytest
from cantools.database.errors import DecodeError
from hypothesis import given
from hypothesis import strategies as st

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


def _value_table(enum_or_names) -> dict[int, str]:
    if isinstance(enum_or_names, dict):
        return {int(v): name for name, v in enum_or_names.items()}
    if isinstance(enum_or_names, tuple):
        return dict(enumerate(enum_or_names))
    return {int(m.value): m.name for m in enum_or_names.__members__.values()}


def test_the_enums_are_the_dbcs_value_tables():
    """vocabulary.py declares every value table of stage.dbc: same numbers, same names."""
    expected = {
        "state": _value_table(protocol.AxisState), "faults": _value_table(protocol.Fault),
        "code": _value_table(protocol.ErrorCode), "controller": _value_table(protocol.CONTROLLERS),
        ("SMC_PARAM", "param"): _value_table(protocol.SMC_PARAMS),
        ("PID_PARAM", "param"): _value_table(protocol.PID_PARAMS),
        "command": {i: m.name for i, m in protocol.COMMANDS.items() if m.name != "PING"},  # PING's answer is PONG
    }
    checked = set()
    for m in DATABASE.messages:
        for sig in m.signals:
            if not sig.choices:
                continue
            table = {int(v): str(name) for v, name in sig.choices.items()}
            if sig.name == "axis":
                assert {v: n for v, n in table.items() if v != protocol.NO_AXIS} == dict(enumerate(protocol.AXES))
                continue
            key = (m.name, sig.name) if (m.name, sig.name) in expected else sig.name
            assert table == expected[key], f"{m.name}.{sig.name}"
            checked.add(key)
    assert checked == set(expected)
    assert {c.name.lower().replace("_", "-") for c in protocol.Controller} == set(protocol.CONTROLLERS)


def test_the_drivers_do_not_import_the_simulator():
    code = "import sys, drivers; assert not any(m.startswith('plant_sim') for m in sys.modules), sys.modules.keys()"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@given(message=st.sampled_from(DATABASE.messages), data=st.binary(min_size=0, max_size=12))
def test_raw_decoding_is_cantools_decoding(message, data):
    """protocol.decode's raw integers (a shift and a mask per signal, laid out from the DBC)
    are what cantools decodes, for any payload; a short one is a DecodeError either way."""
    frame = can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=data)
    try:
        expected = message.decode_simple(data, decode_choices=False, scaling=False)
    except DecodeError:
        with pytest.raises(DecodeError):
            protocol.decode(frame)
        return
    got = protocol.decode(frame)[1]
    assert got == expected and list(got) == list(expected)
