"""The firmware's command interface: which commands it takes in which state, and what an
accepted one does to the axis record (through control.py, the numba side).

A refused command raises `Rejected` with the code its NACK carries and changes nothing.
Targets are as the host sends them, metres from the zero set by SET_ZERO; the record
holds raw encoder coordinates (the offset is applied here, as the real firmware would).
"""

from __future__ import annotations

import math

from drivers.protocol.vocabulary import CONTROLLERS, AxisState, Controller, ErrorCode

from ..params import ProfileParams
from . import control

_STOPPED = (int(AxisState.FAULT), int(AxisState.ESTOP))  # plain ints: an enum member costs a lookup
_BUSY = (int(AxisState.MOVING), int(AxisState.SETTLING))


class Rejected(ValueError):
    """The firmware refused a command; `code` is its NACK's."""

    def __init__(self, code: ErrorCode, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code = code


def axis_number(axes: tuple[str, ...], axis: str) -> int:
    try:
        return axes.index(axis)
    except ValueError:
        raise Rejected(ErrorCode.UNKNOWN_AXIS, f"no axis {axis!r}") from None


def is_busy(rec) -> bool:
    """A move is under way (moving or settling)."""
    return rec["state"] in _BUSY


def _ready(rec, axis: str) -> None:
    if rec["state"] in _STOPPED:
        raise Rejected(ErrorCode.FAULTED, f"axis {axis} is in {AxisState(rec['state']).name}")


def _not_moving(rec, axis: str) -> None:
    if is_busy(rec):
        raise Rejected(ErrorCode.BUSY, f"axis {axis} is moving")


def move(axes, i: int, axis: str, target_m: float, soft_limit_m: float, tick: int) -> None:
    """MOVE of axis `axis`, row i of the axis records."""
    rec = axes[i]
    _ready(rec, axis)
    if is_busy(rec):
        raise Rejected(ErrorCode.BUSY, f"axis {axis} is still moving")
    physical = float(target_m) + rec["zero"] * rec["resolution"]
    if not math.isfinite(physical) or abs(physical) > soft_limit_m:
        raise Rejected(ErrorCode.BEYOND_TRAVEL,
                       f"target {target_m * 1e3:.4f} mm is beyond travel (+-{soft_limit_m * 1e3:g} mm)")
    control.start_move_of(axes, i, physical, tick)


def stop(rec) -> None:
    control.stop_move(rec)


def estop(rec) -> None:
    control.estop(rec)


def clear(rec) -> None:
    control.clear(rec)


def set_zero(rec, axis: str) -> None:
    _ready(rec, axis)
    if rec["state"] != AxisState.IDLE:
        raise Rejected(ErrorCode.BUSY, f"axis {axis} is not idle")
    rec["zero"] = rec["enc"]
    rec["ref_zero"] = rec["x"]  # the reference sensor reads from here too


def set_profile(rec, axis: str, accel: float, vmax: float, accepts: ProfileParams) -> None:
    if not (accepts.accel_range[0] <= accel <= accepts.accel_range[1]
            and accepts.vmax_range[0] <= vmax <= accepts.vmax_range[1]):
        raise Rejected(ErrorCode.BAD_PARAMETER, f"profile accel {accel} m/s^2, vmax {vmax} m/s out of range")
    _not_moving(rec, axis)
    rec["accel"], rec["vmax"] = accel, vmax


DC_CONTROLLERS = {name: number for name, number in CONTROLLERS.items() if number != Controller.STEPPER}


def set_controller(rec, axis: str, name: str) -> None:
    if name not in DC_CONTROLLERS:  # "stepper" is the stepper stage's (model/stepper.py)
        raise Rejected(ErrorCode.BAD_PARAMETER, f"controller {name!r} is not one of {sorted(DC_CONTROLLERS)}")
    _not_moving(rec, axis)
    rec["ctrl"] = CONTROLLERS[name]
    rec["integ"] = 0.0


def set_smc(rec, p1: float, p2: float, mu: float, d: float, kappa: float, ts: float) -> None:
    if not all(math.isfinite(v) and v > 0 for v in (p1, p2, mu, d)):
        raise Rejected(ErrorCode.BAD_PARAMETER, "SMC parameters must be positive")
    rec["p1"], rec["p2"], rec["mu"], rec["d"] = p1, p2, mu, d
    rec["lam"] = kappa * d / (mu * ts)


def set_pid(rec, kp: float, ki: float, kd: float) -> None:
    if not all(math.isfinite(v) and v >= 0 for v in (kp, ki, kd)) or ki == 0:
        raise Rejected(ErrorCode.BAD_PARAMETER, "PID gains must be >= 0 (ki > 0)")
    rec["kp"], rec["ki"], rec["kd"] = kp, ki, kd


def open_loop(rec, axis: str, volts: float, ticks: int, max_ticks: int) -> None:
    """Drive test: `volts` for `ticks` samples (at most max_ticks) with no feedback, then 0 V until CLEAR."""
    _ready(rec, axis)
    if rec["state"] != AxisState.IDLE or not abs(volts) <= rec["u_max"] or not 0 < ticks <= max_ticks:
        raise Rejected(ErrorCode.BAD_PARAMETER, "open loop needs an idle axis, |volts| <= supply, 0 < ticks")
    control.open_loop(rec, float(volts), int(ticks))


__all__ = ["Rejected", "axis_number", "clear", "estop", "is_busy", "move", "open_loop", "set_controller",
           "set_pid", "set_profile", "set_smc", "set_zero", "stop"]
