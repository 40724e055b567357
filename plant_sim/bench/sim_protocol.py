"""The simulator's own control frames (simulator.dbc): lockstep clock and reset. They ride
on the stage's bus beside its protocol, so they are ordered with the commands; only
plant-sim answers them."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import can
import cantools

DATABASE = cast(cantools.database.can.Database, cantools.database.load_file(Path(__file__).with_name("simulator.dbc")))
CONTROL = DATABASE.get_message_by_name("SIM_CONTROL")
CLOCK = DATABASE.get_message_by_name("SIM_CLOCK")
SEED = DATABASE.get_message_by_name("SIM_SEED")
UNTIL_MAX = (1 << 40) - 1


def encode(message: cantools.database.can.Message, **fields) -> can.Message:
    values = {sig.name: 0 for sig in message.signals} | fields
    return can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=message.encode(values))


def decode(frame: can.Message) -> dict | None:
    """The fields of a SIM_CONTROL, SIM_CLOCK or SIM_SEED frame; None for any other frame."""
    if frame.is_extended_id or frame.is_error_frame or frame.is_remote_frame or len(frame.data) != 8 or \
            frame.arbitration_id not in (CONTROL.frame_id, CLOCK.frame_id, SEED.frame_id):
        return None
    return DATABASE.get_message_by_frame_id(frame.arbitration_id).decode_simple(bytes(frame.data), decode_choices=False)


__all__ = ["CLOCK", "CONTROL", "SEED", "UNTIL_MAX", "decode", "encode"]
