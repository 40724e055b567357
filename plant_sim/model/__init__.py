"""The simulated stage's model: DC motor, LuGre friction, encoder and the firmware, fast
(numba) and pure: no bus, no pty, no wall clock. Same seed, same results.

    from plant_sim.model import Stage

The parameters (params.py) import without numba; `Stage` and its events load the
kernels' modules (and numba) when first asked for.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .params import PARAMS_VERSION, TS, StageParams

if TYPE_CHECKING:
    from .stage import AxisSnapshot, Event, FaultRaised, MoveDone, NotDone, Pushed, Rejected, Stage

__all__ = [
    "PARAMS_VERSION", "TS", "AxisSnapshot", "Event", "FaultRaised", "MoveDone", "NotDone", "Pushed", "Rejected",
    "Stage", "StageParams",
]
_IN_STAGE = set(__all__) - {"PARAMS_VERSION", "TS", "StageParams"}


def __getattr__(name: str):
    if name in _IN_STAGE:
        return getattr(importlib.import_module(".stage", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
