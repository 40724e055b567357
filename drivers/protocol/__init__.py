"""The stage's CAN protocol, read from stage.dbc: the one description both the drivers
and the simulated firmware use. Its value tables are declared as enums in vocabulary.py
(checked equal to the DBC's by the tests); the scales come from the DBC itself.

    msg = encode("MOVE", axis="X", seq=7, target=5e-3)    # physical values in (m, V, ...)
    message, fields = decode(msg)                           # raw integers out (counts, ticks)
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import cast

import can
import cantools
from cantools.database.errors import DecodeError

from .vocabulary import (AXES, CONTROLLERS, PID_PARAMS, PROFILE_ACCEL_RANGE, PROFILE_VMAX_RANGE, SMC_PARAMS, TICK_S, AxisState,
                         Controller, ErrorCode, Fault)

DATABASE = cast(cantools.database.can.Database, cantools.database.load_file(Path(__file__).with_name("stage.dbc")))

COUNT_M = DATABASE.get_message_by_name("MOVE").get_signal_by_name("target").scale  # 0.2 um
CLOCK_MASK = 0xFFFFFFFF  # most frames carry the low 32 bits of the stage clock
NO_AXIS = 255  # STOP: every axis; ACK: the command had no axis

COMMANDS = {m.frame_id: m for m in DATABASE.messages if m.senders == ["HOST"]}
QUERIES = frozenset({"PING", "STATUS_REQUEST"})  # answered afresh each time; every other command is deduplicated
COMMAND_RANGE = range(0x010, 0x080)  # the stage's command IDs: an unassigned one here is UNKNOWN_COMMAND


def message(name: str) -> cantools.database.can.Message:
    return DATABASE.get_message_by_name(name)


def encode(name: str, scaling: bool = True, **fields) -> can.Message:
    """A frame of message `name` (8 bytes, unused signals 0). With scaling, values are
    physical (metres, volts, m/s^2) and choice names ("X", "smc-ft") are accepted."""
    msg = DATABASE.get_message_by_name(name)
    values = {sig.name: 0 for sig in msg.signals} | fields
    return can.Message(arbitration_id=msg.frame_id, is_extended_id=False,
                       data=msg.encode(values, scaling=scaling, strict=scaling))


def decode(frame: can.Message, scaling: bool = False) -> tuple[cantools.database.can.Message, dict]:
    """(message, {signal: value}); raw integers by default. KeyError for an unknown ID,
    cantools' DecodeError for a frame of the wrong length."""
    msg = DATABASE.get_message_by_frame_id(frame.arbitration_id)
    raw = None if scaling else _RAW_DECODERS.get(frame.arbitration_id)
    if raw is not None:
        return msg, raw(bytes(frame.data))
    return msg, msg.decode_simple(bytes(frame.data), decode_choices=False, scaling=scaling)


def _raw_decoder(msg: cantools.database.can.Message) -> Callable[[bytes], dict] | None:
    """What msg.decode_simple(data, decode_choices=False, scaling=False) returns, by a shift
    and a mask per signal (the host decodes every frame it hears; cantools' generic path
    costs more than the rest of the routing). Laid out once from the DBC; None for a message
    this cannot decode (big-endian, float or multiplexed signals): cantools decodes those."""
    signals = msg.signals
    if any(sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer or sig.multiplexer_ids
           for sig in signals):
        return None
    layout = [(sig.name, sig.start, (1 << sig.length) - 1, 1 << sig.length if sig.is_signed else 0) for sig in signals]
    length = msg.length

    def decode_raw(data: bytes) -> dict:
        if len(data) < length:
            raise DecodeError(f"Wrong data size: {len(data)} instead of {length} bytes")
        word = int.from_bytes(data[:length], "little")  # (excess bytes are ignored, as cantools does)
        fields = {}
        for name, start, mask, wrap in layout:
            value = (word >> start) & mask
            fields[name] = value - wrap if wrap and value >= wrap >> 1 else value
        return fields

    return decode_raw


_RAW_DECODERS = {m.frame_id: d for m in DATABASE.messages if (d := _raw_decoder(m)) is not None}


__all__ = [
    "AXES", "AxisState", "CLOCK_MASK", "COMMANDS", "COMMAND_RANGE", "CONTROLLERS", "COUNT_M", "Controller", "DATABASE",
    "ErrorCode", "Fault", "NO_AXIS", "PID_PARAMS", "PROFILE_ACCEL_RANGE", "PROFILE_VMAX_RANGE", "QUERIES", "SMC_PARAMS", "TICK_S", "decode", "encode", "message",
]
