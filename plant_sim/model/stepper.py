"""`StepperStage`: the paper's third system, an XY stage driven open loop by stepper motors
(Keyence VHX-6000-like), with the same command interface as `Stage`, so the CAN node,
the server and every plan run on it unchanged.

    stage = StepperStage(seed=0)
    stage.move("X", 5e-3)
    done = stage.run_until_done("X")
    stage.run_for(0.5)
    error = stage.reference_m("X") - 5e-3

What differs from the DC stage (docs/stepper.md):
- one controller, "stepper" (open loop): CONTROLLER refuses pid, smc and smc-ft (BAD_PARAMETER);
  SMC_PARAM, PID_PARAM and OPEN_LOOP are commands its firmware does not have (UNKNOWN_COMMAND);
- the encoder field is the commanded microstep count (there is no encoder), the reference
  sensor the carriage's true position;
- a push by hand does not move it (the lead screw does not back-drive): no MANUAL, no PUSHED;
- a move is done a fixed settle time after its last microstep; no fine tuning, no STALL or
  FOLLOWING_ERROR (nothing is measured to find them).
"""

from __future__ import annotations

import functools

import numpy as np

from drivers.protocol.vocabulary import PROFILE_ACCEL_RANGE, PROFILE_VMAX_RANGE, AXES, AxisState, Controller, ErrorCode, Fault

from . import stepper_kernel as kernel
from .axis_record import EVENT_COLUMNS
from .firmware.commands import Rejected
from .kernel import TRACE_PER_AXIS, reference_noise
from .numba_cache import use_source_keyed_cache
from .stage import AxisSnapshot, MoveDone, StageBase
from .stepper_params import StepperParams

STEPPER = "stepper"  # the one controller (CONTROLLER number 3 in stage.dbc)
STEPPER_CONTROLLER = int(Controller.STEPPER)
_BUSY = (int(AxisState.MOVING), int(AxisState.SETTLING))
_STOPPED = (int(AxisState.FAULT), int(AxisState.ESTOP))


class StepperStage(StageBase):
    run_ticks = staticmethod(kernel.run_stepper_ticks)

    def __init__(self, seed: int = 0, params: StepperParams | None = None, axes: tuple[str, ...] = AXES):
        load_stepper_kernels()  # (and the source-keyed cache) before its kernels first run
        self.params = params or StepperParams()
        self.seed = int(seed)
        self.axis_names = tuple(axes)
        self.tick = 0
        maps = [kernel.stepper_maps(self.params, self.seed, i) for i in range(len(axes))]
        self._map_x0, step = maps[0][0], maps[0][1]
        self._map_inv_dx = 1.0 / step
        self._maps = np.ascontiguousarray(np.stack([m[2] for m in maps]))
        self._axes = kernel.new_stepper_axes(self.params, len(axes), self.seed)
        for i in range(len(axes)):  # where the carriage sits at power-up
            kernel.mechanics_step(self._axes[i], self._maps[i], self._map_x0, self._map_inv_dx)
        self._power_up = self._axes.copy()
        self._events = np.zeros((64, EVENT_COLUMNS))
        self._trace_decimation = 0
        self._landing_decimation = 0
        self._trace_buf = np.zeros((1, 1 + TRACE_PER_AXIS * len(axes)))
        self._trace_rows = 0
        self._trace_chunks: list[np.ndarray] = []

    def reset(self) -> None:
        """Back to the seed's power-up state (the maps are the seed's and are kept)."""
        self.tick = 0
        self._axes[:] = self._power_up
        self._events[:] = 0
        self.enable_trace(0)
        self._trace_chunks, self._trace_rows = [], 0

    # ---- commands -------------------------------------------------------------

    def _ready(self, axis: str):
        rec = self._rec(axis)
        if rec["state"] in _STOPPED:
            raise Rejected(ErrorCode.FAULTED, f"axis {axis} is in {AxisState(rec['state']).name}")
        return rec

    def move(self, axis: str, target_m: float) -> None:
        rec = self._ready(axis)
        if rec["state"] in _BUSY:
            raise Rejected(ErrorCode.BUSY, f"axis {axis} is still moving")
        physical = float(target_m) + rec["zero"] * rec["resolution"]
        limit = self.params.travel.soft_limit
        if not np.isfinite(physical) or abs(physical) > limit:
            raise Rejected(ErrorCode.BEYOND_TRAVEL, f"target {target_m * 1e3:.4f} mm is beyond travel (+-{limit * 1e3:g} mm)")
        kernel.start_move(self._axes[self._index(axis)], physical, self.tick)

    def stop(self, axis: str | None = None) -> None:
        for name in [axis] if axis else self.axis_names:
            kernel.stop_move(self._axes[self._index(name)])

    def estop(self) -> list[MoveDone]:
        """No more steps on any axis (the motor holds: the screw does not back-drive); returns the moves it ended."""
        ended = [self._aborted(name) for name in self.axis_names if self._rec(name)["state"] in _BUSY]
        for rec in self._axes:
            rec["state"] = int(AxisState.ESTOP)
            rec["stopped"] = 1
        return ended

    def clear(self, axis: str) -> list[MoveDone]:
        i = self._index(axis)
        ended = [self._aborted(axis)] if self._axes[i]["state"] in _BUSY else []
        self._axes[i]["faults"] = 0
        kernel.hold_here(self._axes[i])
        return ended

    def _aborted(self, axis: str) -> MoveDone:
        rec = self._rec(axis)
        return MoveDone(axis, self.tick, self.encoder_counts(axis), self.tick - int(rec["move_tick"]), 0,
                        stopped=True, aborted=True)

    def set_zero(self, axis: str) -> None:
        rec = self._ready(axis)
        if rec["state"] != AxisState.IDLE:
            raise Rejected(ErrorCode.BUSY, f"axis {axis} is not idle")
        rec["zero"] = rec["enc"]
        rec["ref_zero"] = rec["x"]

    def set_profile(self, axis: str, accel: float, vmax: float) -> None:
        rec = self._rec(axis)
        if not (PROFILE_ACCEL_RANGE[0] <= accel <= PROFILE_ACCEL_RANGE[1] and PROFILE_VMAX_RANGE[0] <= vmax <= PROFILE_VMAX_RANGE[1]):
            raise Rejected(ErrorCode.BAD_PARAMETER, f"profile accel {accel} m/s^2, vmax {vmax} m/s out of range")
        if rec["state"] in _BUSY:
            raise Rejected(ErrorCode.BUSY, f"axis {axis} is moving")
        rec["accel"], rec["vmax"] = accel, vmax

    def set_controller(self, axis: str, name: str) -> None:
        rec = self._rec(axis)
        if name != STEPPER:
            raise Rejected(ErrorCode.BAD_PARAMETER, f"the stepper stage runs open loop: its one controller is "
                                                            f"{STEPPER!r}, not {name!r}")
        if rec["state"] in _BUSY:
            raise Rejected(ErrorCode.BUSY, f"axis {axis} is moving")

    def _no_such_command(self, what: str):
        raise Rejected(ErrorCode.UNKNOWN_COMMAND, f"the stepper stage's firmware has no {what}")

    def set_smc(self, axis: str, *gains) -> None:
        self._no_such_command("SMC parameters")

    def set_pid(self, axis: str, *gains) -> None:
        self._no_such_command("PID parameters")

    def smc_gains(self, axis: str):
        self._no_such_command("SMC parameters")

    def pid_gains(self, axis: str):
        self._no_such_command("PID parameters")

    def open_loop(self, axis: str, volts: float, ticks: int) -> None:
        self._no_such_command("open-loop drive test (it has no DC drive)")

    def push(self, axis: str, force_n: float, duration_s: float) -> None:
        """A hand pushing the stage: the lead screw does not back-drive and the motor holds, so nothing moves."""
        self._index(axis)

    # ---- time -----------------------------------------------------------------

    def _nothing_moves(self) -> bool:
        return not self._trace_decimation and kernel.stepper_quiescent(self._axes)

    # ---- readings -------------------------------------------------------------

    def encoder_counts(self, axis: str) -> int:
        """What the protocol calls the encoder: the commanded microstep count (there is no encoder)."""
        rec = self._rec(axis)
        return int(rec["enc"]) - int(rec["zero"])

    def position_m(self, axis: str) -> float:
        return self.encoder_counts(axis) * self.params.encoder.resolution

    def reference_m(self, axis: str) -> float:
        i = self._index(axis)
        rec = self._axes[i]
        noise = self.params.encoder.reference_noise * reference_noise(self.seed, i, self.tick)
        return float(rec["x"] - rec["ref_zero"] + noise)

    def lost_steps(self, axis: str) -> int:
        """Full steps the motor of `axis` has missed since power-up (the firmware cannot know)."""
        return int(self._rec(axis)["lost_steps"])

    def status(self, axis: str) -> AxisSnapshot:
        rec = self._rec(axis)
        return AxisSnapshot(axis, self.tick, AxisState(int(rec["state"])), Fault(int(rec["faults"])),
                          Controller.STEPPER, self.encoder_counts(axis),
                          int(round(rec["target"] / rec["resolution"])) - int(rec["zero"]))

    def is_quiescent(self) -> bool:
        return kernel.stepper_quiescent(self._axes)

    def voltage(self, axis: str) -> float:
        self._index(axis)
        return 0.0


@functools.cache  # once per process
def load_stepper_kernels() -> None:
    """Load (or compile) the stepper's numba kernels now, before a server takes commands."""
    use_source_keyed_cache()
    params = StepperParams()
    axes = kernel.new_stepper_axes(params, 1, 0)
    x0, step, maps = kernel.stepper_maps(params, 0, 0)
    events = np.zeros((64, EVENT_COLUMNS))
    trace = np.zeros((4, 1 + TRACE_PER_AXIS))
    kernel.mechanics_step(axes[0], maps, x0, 1.0 / step)
    kernel.start_move(axes[0], 1e-6, 0)
    kernel.run_stepper_ticks(axes, 0, 2, maps[None], x0, 1.0 / step, 2e-9, 0, events, trace, 1, 0, True)
    kernel.stop_move(axes[0])
    kernel.hold_here(axes[0])
    kernel.stepper_quiescent(axes)


__all__ = ["STEPPER", "STEPPER_CONTROLLER", "StepperStage", "load_stepper_kernels"]
