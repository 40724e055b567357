"""The simulated stage's model: DC motor, LuGre friction, encoder and the firmware, fast (no I/O)."""

from ._numba_cache import use_source_keyed_cache

use_source_keyed_cache()  # before any kernel is compiled

from .params import PARAMS_VERSION, TS, StageParams
from .stage import (
    AXIS_NAMES, AxisState, AxisStatus, CommandRejected, Controller, Event, Fault, FaultRaised,
    MoveDone, Pushed, RejectCode, Stage, StageError,
)

__all__ = [
    "AXIS_NAMES", "AxisState", "AxisStatus", "CommandRejected", "Controller", "Event", "Fault",
    "FaultRaised", "MoveDone", "PARAMS_VERSION", "Pushed", "RejectCode", "Stage", "StageError",
    "StageParams", "TS",
]
