"""The simulated stage with no bus: what a plan uses of drivers.StageClient and of the
telemetry port, served straight from a `Stage` in this process (for campaigns of many
simulated units, where the bus would only cost time).

    direct = DirectStage(Stage(seed=1, params=params))
    clock = rig.lockstep.DirectClock(direct)        # the host's lockstep, as over the bus
    direct.client.before_blocking = clock.run_to_event
    direct.client.move_and_wait("X", 5e-3)           # like StageClient
    frames = direct.telemetry.read_batch()           # like drivers.TelemetryReader

The stage clock only advances when the host grants it, by the rule the bus server follows
in lockstep (pacing.Grant, through `grant`): so a unit run here and the same unit run over
the bus (`rig run --unit`) see every command at the same tick and give the same rows, bit
for bit. What crosses the bus crosses the same codecs here (targets and volts as CAN
signals, telemetry as UART frames, the newest frame held until the next as the reader
holds it), so the numbers a plan sees are those it would see over the bus.
Timeouts are stage time here (there is no other clock to wait on).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numba import njit

from drivers import protocol
from drivers.errors import CommandRejected, StageError, StageFault, StageTimeout, TargetOutOfRange
from drivers.protocol import AXES, COUNT_M, TICK_S, AxisState, Fault
from drivers.protocol.telemetry import NM, frame_dtype, wire_dtype
from drivers.results import AxisStatus, MoveResult

from ..model.kernel import TRACE_FIELDS
from ..model.stage import FaultRaised, MoveDone, Rejected, Stage
from .pacing import Grant


def _on_the_wire(name: str, signal: str, value: float, **fields) -> float:
    """`value` as the stage would decode it from the CAN frame (quantised, clipped by the codec)."""
    return _decoded(name, signal, value, tuple(sorted(fields.items())))


@functools.lru_cache(maxsize=4096)  # plans send the same targets and gains again and again
def _decoded(name: str, signal: str, value: float, fields: tuple) -> float:
    try:
        frame = protocol.encode(name, True, seq=0, **(dict(fields) | {signal: value}))
    except Exception as err:
        raise ValueError(f"{name} {signal}={value} does not fit the protocol: {err}") from None
    return float(protocol.decode(frame, scaling=True)[1][signal])


@njit(cache=True)  # (numba's cache sees only this file: what it takes from elsewhere comes as arguments)
def _fill_frames(data, seq0, offsets, scales, zeros, seq, tick, metres, counts, floats, states):
    """Telemetry frames (their fields' views) from the kernel's trace rows, each value through
    its wire type (_WIRE): per axis target, profile and reference in whole units of `scales`
    (counts, nm, nm) from zero (`offsets`, m); the encoder in counts from `zeros`; voltage
    and sigma as float32; the state as a byte."""
    per_axis = (data.shape[1] - 1) // zeros.shape[0]  # TRACE_FIELDS
    for k in range(data.shape[0]):
        seq[k] = (seq0 + k) & 0xFFFFFFFF
        tick[k] = np.int64(data[k, 0])
        for i in range(zeros.shape[0]):
            c = 1 + per_axis * i
            for j in range(3):
                metres[3 * i + j][k] = np.int32(np.rint((data[k, c + j] - offsets[i, j]) / scales[j])) * scales[j]
            counts[i][k] = np.int32(np.int64(data[k, c + 3]) - zeros[i])
            floats[2 * i][k] = np.float32(data[k, c + 4])
            floats[2 * i + 1][k] = np.float32(data[k, c + 5])
            states[i][k] = np.uint8(np.int64(data[k, c + 6]))


# what _fill_frames takes each trace column to: the telemetry frame's wire types
_WIRE = {"target": "<i4", "profile": "<i4", "reference": "<i4", "encoder": "<i4", "voltage": "<f4", "sigma": "<f4",
         "state": "u1"}
_SCALES = np.array([COUNT_M, NM, NM])  # metres per unit of target, profile, reference on the wire


class DirectStage:
    """One Stage, with a client and a telemetry reader on it."""

    def __init__(self, stage: Stage):
        self.stage = stage
        self.client = DirectClient(self)
        self.telemetry = DirectTelemetry(self)
        self.done: dict[str, MoveDone] = {}
        self.faults: dict[str, FaultRaised] = {}

    def run(self, n_ticks: int, stop_on_event: bool = False) -> list:
        events = self.stage.run(n_ticks, stop_on_event)
        for event in events:
            if isinstance(event, MoveDone):
                self.done[event.axis] = event
            elif isinstance(event, FaultRaised):
                self.faults[event.axis] = event
        return events

    def grant(self, until: int, stop_on_event: bool = False, trace_rows: int = 0) -> dict:
        """Run the clock as the server does on a SIM_CONTROL in lockstep with these fields;
        returns what its SIM_CLOCK answer would say: {"tick": ..., "event": ...}."""
        grant, event = Grant.asked(self.stage, until, stop_on_event, trace_rows), False
        while grant is not None:
            over, event = grant.ends(self.stage, self.run(grant.until - self.stage.tick, stop_on_event=True))
            if over:
                break
        return {"tick": self.stage.tick, "event": event}

    def reset(self) -> None:
        """Back to the seed's power-up state (a SIM_CONTROL with reset)."""
        self.stage.reset()
        self.done.clear()
        self.faults.clear()
        self.telemetry.discard()


class DirectClient:
    """The part of drivers.StageClient that plans use, with the same results and errors."""

    def __init__(self, direct: DirectStage):
        self._direct, self._stage = direct, direct.stage
        limit = self._stage.params.travel.soft_limit  # the firmware's own, as rig.connection takes it
        self.travel_limits_m = (-limit, limit)
        self._seq = 0
        self._moves: dict[str, int] = {}  # axis -> seq of its last move
        self.before_blocking: Callable[[float], bool] | None = None  # as StageClient's: stage s left -> an event came

    def _call(self, fn, *args):
        try:
            return fn(*args)
        except Rejected as err:  # the firmware's NACK, as the driver raises it
            raise CommandRejected(err.code, str(err)) from None

    def move(self, axis: str, target_m: float) -> int:
        TargetOutOfRange.check(axis, target_m, self.travel_limits_m)
        self._axis(axis)
        self._call(self._stage.move, axis, _on_the_wire("MOVE", "target", target_m, axis=axis))
        self._seq = (self._seq + 1) & 0xFFFF
        self._moves[axis] = self._seq
        self._direct.done.pop(axis, None)
        self._direct.faults.pop(axis, None)
        return self._seq

    def move_together(self, targets: dict[str, float], then_wait_s: float | None = None) -> dict[str, int]:
        """(then_wait_s: nothing to send ahead, no bus)"""
        for axis, target_m in targets.items():  # every target checked before any moves, as StageClient does
            TargetOutOfRange.check(axis, target_m, self.travel_limits_m)
            self._axis(axis)
        return {axis: self.move(axis, target_m) for axis, target_m in targets.items()}

    def wait_together(self, axes, timeout_s: float = 30.0) -> dict[str, MoveResult]:
        return {axis: self.wait_done(axis, timeout_s) for axis in dict.fromkeys(axes)}

    def wait_done(self, axis: str, timeout_s: float = 30.0) -> MoveResult:
        if axis not in self._moves:
            raise StageError(f"no move of axis {axis} to wait for")
        deadline = self._stage.tick + int(timeout_s / TICK_S)
        direct = self._direct
        while axis not in direct.done:
            if axis in direct.faults:
                raise StageFault(axis, Fault(int(direct.faults[axis].faults)), self.status(axis).state,
                                 tick=direct.faults[axis].tick)
            if self._stage.tick >= deadline:
                raise StageTimeout(f"axis {axis}: move (seq {self._moves[axis]}) not done within {timeout_s:g} s of stage time")
            if self.before_blocking is not None:  # the host's clock (rig.lockstep.DirectClock)
                self.before_blocking((deadline - self._stage.tick) * TICK_S)
            else:
                direct.run(deadline - self._stage.tick, stop_on_event=True)
        done = direct.done.pop(axis)
        return MoveResult(axis=axis, seq=self._moves[axis], position_counts=done.position_counts,
                          position_m=done.position_counts * COUNT_M, settle_ticks=done.settle_ticks,
                          settle_time_s=done.settle_ticks * TICK_S, fine_tune_loops=done.fine_tune_loops,
                          stopped=done.stopped, tick=done.tick)

    def check_move(self, axis: str, read_at: int | None = None) -> None:
        """Before the last move of `axis` is scored: StageFault if the axis faulted (or was
        emergency-stopped) since the move began."""
        fault = self._direct.faults.get(axis)
        if axis in self._moves and fault is not None:
            raise StageFault(axis, Fault(int(fault.faults)), self.status(axis).state, tick=fault.tick)

    def move_and_wait(self, axis: str, target_m: float, timeout_s: float = 30.0) -> MoveResult:
        self.move(axis, target_m)
        return self.wait_done(axis, timeout_s)

    def ping(self) -> int:
        return self._stage.tick

    def status(self, axis: str) -> AxisStatus:
        st = self._call(self._stage.status, self._axis(axis))
        return AxisStatus(axis=axis, tick=st.tick, state=AxisState(int(st.state)), faults=Fault(int(st.faults)),
                          position_counts=st.position_counts, position_m=st.position_counts * COUNT_M, rejected_frames=0)

    def open_loop(self, axis: str, volts: float, ticks: int) -> None:
        self._call(self._stage.open_loop, self._axis(axis), _on_the_wire("OPEN_LOOP", "volts", volts, axis=axis), int(ticks))

    def set_telemetry_rate(self, divider_ticks: int, landing_ticks: int = 0) -> None:
        self._stage.enable_trace(int(divider_ticks), landing=int(landing_ticks))

    def set_status_rate(self, divider_ticks: int) -> None:
        pass  # nobody listens for periodic status here

    def set_controller(self, axis: str, name: str) -> None:
        self._call(self._stage.set_controller, self._axis(axis), name)

    def set_profile(self, axis: str, accel_m_s2: float, vmax_m_s: float) -> None:
        self._call(self._stage.set_profile, self._axis(axis), accel_m_s2, vmax_m_s)

    def set_smc_params(self, axis: str, p1: float, p2: float, mu: float, d: float) -> None:
        values = [_on_the_wire("SMC_PARAM", "value", v, axis=axis, param=i) for i, v in enumerate((p1, p2, mu, d))]
        self._call(self._stage.set_smc, self._axis(axis), *values)

    def set_pid_params(self, axis: str, kp: float, ki: float, kd: float) -> None:
        values = [_on_the_wire("PID_PARAM", "value", v, axis=axis, param=i) for i, v in enumerate((kp, ki, kd))]
        self._call(self._stage.set_pid, self._axis(axis), *values)

    def stop(self, axis: str | None = None) -> None:
        self._call(self._stage.stop, axis)

    def estop(self) -> None:
        self._stage.estop()

    def clear(self, axis: str) -> None:
        self._call(self._stage.clear, self._axis(axis))

    def set_zero(self, axis: str) -> None:
        self._call(self._stage.set_zero, self._axis(axis))

    def last_push(self, axis: str) -> int | None:
        return None

    @staticmethod
    def _axis(axis: str) -> str:
        if axis not in AXES:
            raise ValueError(f"no axis {axis!r}: the stage has {', '.join(AXES)}")
        return axis

    def close(self) -> None:
        pass

    def __enter__(self) -> DirectClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DirectTelemetry:
    """drivers.TelemetryReader's read_batch on the stage's trace. Each value goes through
    its wire type (reference in whole nm, voltage as float32, ...) as over the UART, and the
    newest frame is held until the next comes, as the reader holds it."""

    def __init__(self, direct: DirectStage):
        self._direct, self._stage = direct, direct.stage
        self.dtype = frame_dtype(direct.stage.axis_names)
        wire = wire_dtype(direct.stage.axis_names)
        assert list(TRACE_FIELDS) == list(_WIRE) and all(
            wire[f"{axis}.{name}"] == np.dtype(kind) for axis in direct.stage.axis_names for name, kind in _WIRE.items())
        self.discard()

    def discard(self) -> None:
        """Forget what the stage recorded and not yet read (a reset)."""
        if self._stage.trace_rows:
            self._stage.take_trace_array()
        self._seq = 0
        self._held = np.zeros(0, self.dtype)

    def read_batch(self, timeout: float = 1.0) -> np.ndarray:
        """The frames recorded since the last call but the newest (maybe none). The clock does
        not run here: the host grants it (before_blocking of the telemetry tap)."""
        if not self._stage.trace_rows:
            return self._held[:0]
        data = self._stage.take_trace_array()  # as the firmware has it: the zeros are taken off here
        n, held = len(data), len(self._held)
        frames = np.empty(held + n, self.dtype)
        frames[:held] = self._held
        out = frames[held:]
        axes, res = self._stage.axis_names, self._stage.params.encoder.resolution
        zeros = [self._stage.zeros(axis) for axis in axes]
        _fill_frames(data, self._seq, np.array([(z * res, z * res, r) for z, r in zeros]), _SCALES,
                     np.array([z for z, _ in zeros], dtype=np.int64), out["seq"], out["tick"],
                     tuple(out[f"{a}.{name}"] for a in axes for name in ("target", "profile", "reference")),
                     tuple(out[f"{a}.encoder"] for a in axes),
                     tuple(out[f"{a}.{name}"] for a in axes for name in ("voltage", "sigma")),
                     tuple(out[f"{a}.state"] for a in axes))
        self._seq = (self._seq + n) & 0xFFFFFFFF
        self._held = frames[-1:]
        return frames[:-1]

    def close(self) -> None:
        pass


__all__ = ["DirectClient", "DirectStage", "DirectTelemetry"]
