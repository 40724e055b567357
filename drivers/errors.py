"""What the drivers raise. Every error is a StageError."""

from __future__ import annotations


class StageError(RuntimeError):
    """Something went wrong talking to the stage."""


class StageTimeout(StageError, TimeoutError):
    """No answer, or not done, in time; the message says what was waited for."""


class StageFault(StageError):
    """The stage reported a fault (or an emergency stop) on an axis."""

    def __init__(self, axis: str, faults, state=None, message: str = ""):
        self.axis, self.faults, self.state = axis, faults, state
        where = f" ({state.name})" if state is not None else ""
        super().__init__(message or f"axis {axis} faulted{where}: {faults!r}")


class CommandRejected(StageError):
    """The stage answered a command with a NACK; `code` says why."""

    def __init__(self, code, message: str):
        self.code = code
        super().__init__(f"{getattr(code, 'name', code)}: {message}")


class ProtocolError(StageError):
    """The stage sent a frame that does not follow the protocol."""


class TargetOutOfRange(StageError, ValueError):
    """The driver refused a target beyond travel before sending it."""


__all__ = ["CommandRejected", "ProtocolError", "StageError", "StageFault", "StageTimeout", "TargetOutOfRange"]
