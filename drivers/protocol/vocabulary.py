"""The protocol's words as Python types, declared once for both ends of the bus: the
value tables of stage.dbc as real enums (so type checkers and editors see them;
tests/test_protocol.py checks them equal to the DBC's), and the stage clock's tick.

No cantools here: the simulated firmware's numba kernels read these too.
"""

from __future__ import annotations

import enum

TICK_S = 102e-6  # the stage clock's tick (the firmware's sample period Ts): every tick on the bus is one
AXES = ("X", "Y")  # in axis-number order


class AxisState(enum.IntEnum):
    """STATUS / TELEMETRY `state`: what the firmware is doing with the axis."""

    IDLE = 0  # holding its setpoint, ready for a move
    MOVING = 1  # following the profile
    SETTLING = 2  # profile done: waiting until still, fine tuning
    MANUAL = 3  # being pushed by hand: drive off, setpoint adopted when still
    FAULT = 4  # drive off until cleared
    ESTOP = 5  # emergency stop: drive off until cleared
    OPEN_LOOP = 6  # test mode: a commanded voltage for some ticks, then 0 V, no feedback


class Fault(enum.IntFlag):
    """STATUS / FAULT `faults`: the fault bits, kept until CLEAR."""

    NONE = 0
    TRAVEL_LIMIT = 1  # the limit switch
    STALL = 2  # did not settle within the move timeout
    FOLLOWING_ERROR = 4  # too far behind the profile


class ErrorCode(enum.IntEnum):
    """ACK `code`: 0 accepted, else why the firmware refused the command (a NACK)."""

    OK = 0
    UNKNOWN_AXIS = 1
    BEYOND_TRAVEL = 2
    BUSY = 3
    BAD_PARAMETER = 4
    FAULTED = 5
    BAD_LENGTH = 6
    UNKNOWN_COMMAND = 7


class Controller(enum.IntEnum):
    """CONTROLLER `controller`: the position controller of an axis."""

    PID = 0
    SMC = 1
    SMC_FT = 2  # SMC with fine tuning (Fig. 10)
    STEPPER = 3  # the stepper stage's one, open-loop mode (docs/stepper.md); the DC stage refuses it


CONTROLLERS = {"pid": Controller.PID, "smc": Controller.SMC, "smc-ft": Controller.SMC_FT,
               "stepper": Controller.STEPPER}  # the DBC's names
SMC_PARAMS = ("p1", "p2", "mu", "d")  # SMC_PARAM `param`, in number order
PID_PARAMS = ("kp", "ki", "kd")  # PID_PARAM `param`, in number order
# What the firmware accepts (docs/protocol.md; anything else is NACKed BAD_PARAMETER): PROFILE's accel and
# vmax within these (inclusive; narrower than the frame's u16 / u24 fields), every SMC_PARAM value > 0,
# every PID_PARAM value >= 0 and ki > 0. The simulated firmware refuses by these, the rig checks -o by them.
PROFILE_ACCEL_RANGE = (1e-3, 5.0)  # m/s^2
PROFILE_VMAX_RANGE = (1e-5, 0.1)  # m/s

__all__ = ["AXES", "AxisState", "CONTROLLERS", "Controller", "ErrorCode", "Fault", "PID_PARAMS", "PROFILE_ACCEL_RANGE",
           "PROFILE_VMAX_RANGE", "SMC_PARAMS", "TICK_S"]
