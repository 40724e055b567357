"""What the drivers raise. Every error is a StageError."""

from __future__ import annotations


class StageError(RuntimeError):
    """Something went wrong talking to the stage."""


class StageTimeout(StageError, TimeoutError):
    """No answer, or not done, in time; the message says what was waited for."""


class TelemetryTimeout(StageTimeout):
    """No telemetry frame up to the stage tick waited for, in time."""


class TelemetryGap(StageError):
    """No telemetry frame near enough to the stage tick asked for: frames were lost or
    dropped there (the reader's counters say how many), or the tick is no longer kept.
    A reading from further off could be anything."""


class TelemetryUntrusted(StageError):
    """Telemetry frames one stage could not have sent: a second stream on the port (a seq
    taken again or going back, more frames than one a tick), or frames stamped later than
    the stage's clock. Every later wait and query of that telemetry raises it again."""

    PREFIX = "the telemetry cannot be trusted: "

    def __init__(self, seen: str):
        self.seen = seen
        super().__init__(self.PREFIX + seen)


class StageFault(StageError):
    """The stage reported a fault (or an emergency stop) on an axis; `tick` is the stage
    clock of the report when known."""

    def __init__(self, axis: str, faults, state=None, message: str = "", tick: int | None = None):
        self.axis, self.faults, self.state, self.tick = axis, faults, state, tick
        when = f" at stage tick {tick}" if tick is not None else ""
        if getattr(state, "name", None) == "ESTOP":
            default = f"axis {axis}: emergency stop{when}"
        else:
            default = f"axis {axis} faulted{f' ({state.name})' if state is not None else ''}{when}: {faults!r}"
        super().__init__(message or default)


class CommandRejected(StageError):
    """The stage answered a command with a NACK; `code` says why, `command` which it was (e.g. "CONTROLLER"),
    `fields` what it carried (e.g. {"axis": 0, "param": "p1", "value": -1.0}; {} when not known)."""

    def __init__(self, code, message: str, command: str = "", fields: dict | None = None):
        self.code, self.command, self.fields = code, command, dict(fields or {})
        super().__init__(f"{getattr(code, 'name', code)}: {message}")


class ProtocolError(StageError):
    """The stage sent a frame that does not follow the protocol."""


class ForeignNode(ProtocolError):
    """Frames on the stage's IDs that one stage could not have sent: a second stage, or
    another node answering for it. Classic CAN has no authentication, so nothing heard
    on the bus can be trusted after this; every later call raises it again."""

    PREFIX = "another node answers on the stage's IDs: "

    def __init__(self, seen: str):
        self.seen = seen
        super().__init__(self.PREFIX + seen)


class ForeignCommand(StageError):
    """Another host commanded the stage while this client had it (a MOVE, STOP, CLEAR, SET_ZERO,
    a controller, gain or profile, even between this client's moves: its change lasts): what
    was measured is not the stage's doing alone."""


class MoveStopped(ForeignCommand):
    """A move ended stopped short of its target by a STOP this client did not send (another
    host on the bus): it was not a measurement of the stage."""


class TargetOutOfRange(StageError, ValueError):
    """The driver refused a target beyond travel before sending it."""

    @classmethod
    def check(cls, axis: str, target_m: float, limits: tuple[float, float]) -> None:
        """Raises it for a target outside limits (low, high) in metres, NaN too."""
        low, high = limits
        if not low <= target_m <= high:
            raise cls(f"target {target_m * 1e3:.4f} mm of axis {axis} is beyond travel "
                      f"({low * 1e3:g} .. {high * 1e3:g} mm)")


__all__ = ["CommandRejected", "ForeignCommand", "ForeignNode", "MoveStopped", "ProtocolError", "StageError", "StageFault", "StageTimeout", "TargetOutOfRange",
           "TelemetryGap", "TelemetryTimeout", "TelemetryUntrusted"]
