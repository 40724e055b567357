"""How far the stage clock may run now.

A speed factor (realtime = 1) paces stage time to wall time. `max` runs flat out while
the stage is busy, and while it is quiescent (nothing but the clock changes) at no more
than `idle_speed` times real time, so a host that waits does not send stage time and
telemetry running away; once the host has said nothing for IDLE_HOLD_S, a quiescent
stage goes at real time (an idle simulator at 1000x would keep a core busy).
In lockstep (see server.py) the host's grants replace all of this.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.protocol import AxisState

from ..model.params import TS
from ..model.any_stage import AnyStage
from ..model.stage import MoveDone

FLAT_OUT = 1 << 62
MAX_LAG_S = 0.1  # further behind than this (a pause, a slow host), the debt is forgiven
STEP_S = 1e-3  # paced time is let go in steps of this much wall time: batches worth running
IDLE_HOLD_S = 1.0


def parse_speed(text: str) -> float | None:
    """'max' -> None, 'realtime' -> 1.0, '<factor>' -> factor."""
    if text == "max":
        return None
    if text == "realtime":
        return 1.0
    factor = float(text)
    if not factor > 0:
        raise ValueError(f"speed must be max, realtime or a factor > 0, not {text!r}")
    return factor


class Pacer:
    def __init__(self, speed: float | None, idle_speed: float = 1000.0):
        self.speed, self.idle_speed = speed, idle_speed
        self._anchor: tuple[float, int] | None = None  # (wall time, tick) pacing counts from
        self._heard = float("-inf")  # when the host last sent something
        self._rate_now = 0.0

    def heard(self, now: float) -> None:
        self._heard = now

    def budget(self, tick: int, busy: bool, now: float) -> tuple[int, float]:
        """(ticks that may run now, seconds until the next one may if none)."""
        if self.speed is None and busy:
            self._anchor = None
            return FLAT_OUT, 0.0
        speed = self.speed or (self.idle_speed if now - self._heard < IDLE_HOLD_S else 1.0)
        rate = speed / TS  # ticks per wall second
        if rate != self._rate_now:
            self._anchor, self._rate_now = None, rate
        if self._anchor is None:
            self._anchor = (now, tick)
        wall0, tick0 = self._anchor
        due = tick0 + int((now - wall0) * rate)
        if due - tick > rate * MAX_LAG_S:
            self._anchor, due = (now, tick), tick
        step = max(1, int(rate * STEP_S))
        if due - tick >= step:
            return due - tick, 0.0
        return 0, (tick + step - tick0) / rate - (now - wall0)


@dataclass(frozen=True)
class Grant:
    """Lockstep: the host lets the clock run up to tick `until` (or to the next event).
    The one rule of how far a SIM_CONTROL (simulator.dbc) runs the stage: the server
    applies it to the frames it gets, the no-bus adapter (direct.py) to its calls."""

    until: int
    stop_on_event: bool
    seq: int = 0  # of the SIM_CONTROL that granted it, for the answer

    @classmethod
    def asked(cls, stage: AnyStage, until: int, stop_on_event: bool = False, trace_rows: int = 0,
              seq: int = 0) -> Grant | None:
        """What a SIM_CONTROL in lockstep grants: up to tick `until`, or with trace_rows, just past
        the sample that logs the last of that many trace rows from `until` on. None when the clock
        has nowhere to go (it is there, or it is to stop at an event and nothing moves)."""
        divider = stage.trace_decimation
        if trace_rows and divider:
            until = -(-until // divider) * divider + (trace_rows - 1) * divider + 1
        if until <= stage.tick or (stop_on_event and not moving(stage)):
            return None
        return cls(int(until), bool(stop_on_event), seq)

    def ends(self, stage: AnyStage, events: list) -> tuple[bool, bool]:
        """After a batch that brought `events`: (whether the grant is over, whether an event ended it)."""
        event = bool(events) and self.stop_on_event and worth_stopping(stage, events)
        return event or stage.tick >= self.until, event


def moving(stage: AnyStage) -> bool:
    return any(stage.state(axis) in (AxisState.MOVING, AxisState.SETTLING) for axis in stage.axis_names)


def worth_stopping(stage: AnyStage, events: list) -> bool:
    """An event the host waits for: anything but a move's end while another axis still moves
    (a host waiting for both would only ask to run on)."""
    return not all(isinstance(e, MoveDone) for e in events) or not moving(stage)


__all__ = ["FLAT_OUT", "Grant", "Pacer", "moving", "parse_speed", "worth_stopping"]
