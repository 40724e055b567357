"""The simulated stage's model: DC motor, LuGre friction, encoder and the firmware, fast
(numba) and pure: no bus, no pty, no wall clock. Same seed, same results.

    from plant_sim.model import Stage
"""

from .params import PARAMS_VERSION, TS, StageParams
from .stage import AxisSnapshot, Event, FaultRaised, MoveDone, NotDone, Pushed, Rejected, Stage

__all__ = [
    "PARAMS_VERSION", "TS", "AxisSnapshot", "Event", "FaultRaised", "MoveDone", "NotDone", "Pushed", "Rejected",
    "Stage", "StageParams",
]
