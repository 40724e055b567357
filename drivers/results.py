"""What the stage reports back: a finished move and an axis' status."""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import AxisState, Fault


@dataclass(frozen=True)
class MoveResult:
    axis: str
    seq: int  # of the MOVE command
    position_counts: int  # final encoder position
    position_m: float
    settle_ticks: int  # from the command to done, stage clock
    settle_time_s: float
    fine_tune_loops: int
    stopped: bool  # ended by STOP rather than at its target
    tick: int  # stage clock at done
    aborted: bool = False  # ended by a fault, ESTOP or CLEAR (wait_done raises StageFault for it)


@dataclass(frozen=True)
class AxisStatus:
    axis: str
    tick: int  # stage clock when the status was taken
    state: AxisState
    faults: Fault
    position_counts: int
    position_m: float
    rejected_frames: int  # command frames the stage has refused (all axes, 16-bit, wraps)


__all__ = ["AxisStatus", "MoveResult"]
