"""`Stage`: the simulated XY stage as a Python object, with no bus in between.

    stage = Stage(seed=1)
    stage.set_controller("X", "smc-ft")
    stage.move("X", 5e-3)
    done = stage.run_until_done("X")
    stage.run_for(0.5)
    error = stage.reference_m("X") - 5e-3

Positions are metres from the zero set by `set_zero` (the centre of travel at
start); time is the stage clock, in ticks of Ts. Same seed, same results.
Commands that the firmware would refuse raise `Rejected` (firmware/commands.py, with the
NACK's code) and change nothing. The enums are the protocol's (drivers/protocol/vocabulary.py).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.protocol.vocabulary import AXES, AxisState, Controller, Fault

from .axis_record import EVENT_COLUMNS, EventKind, new_axes
from .firmware import commands, control
from .firmware.commands import Rejected
from .friction_map import coulomb_map
from .kernel import TRACE_FIELDS, TRACE_PER_AXIS, quiescent, reference_noise, run_ticks
from .numba_cache import use_source_keyed_cache
from .params import TS, StageParams


@dataclass(frozen=True)
class MoveDone:
    axis: str
    tick: int
    position_counts: int
    settle_ticks: int  # from the command to done, in Ts
    fine_tune_loops: int
    stopped: bool  # ended short of its target (by STOP, or aborted)
    aborted: bool = False  # ended by a fault, ESTOP or CLEAR: the drive went off (or held) where it was

    @property
    def settle_time_s(self) -> float:
        return self.settle_ticks * TS


@dataclass(frozen=True)
class FaultRaised:
    axis: str
    tick: int
    faults: Fault
    position_counts: int


@dataclass(frozen=True)
class Pushed:
    axis: str
    tick: int
    position_counts: int  # where the hand left it: the new setpoint


Event = MoveDone | FaultRaised | Pushed


@dataclass(frozen=True)
class AxisSnapshot:
    """One axis as the firmware has it at one tick, in encoder counts from zero."""

    axis: str
    tick: int
    state: AxisState
    faults: Fault
    controller: Controller
    position_counts: int
    target_counts: int


class NotDone(RuntimeError):
    """run_until_done ended without the move's end: the axis faulted or the stage clock ran out."""


class StageBase:
    """What every simulated stage (this DC one, the stepper) shares: its axes by name,
    running in stage time (its numba kernel in batches, their events decoded), the trace,
    and the readings that mean the same. A subclass sets `axis_names`, `tick`, `seed`,
    `_axes` (records with x, zero and ref_zero), the friction maps, `_events` and the trace
    fields of __init__, and `run_ticks`: its numba kernel (plant_sim.model.kernel.run_ticks or the
    stepper's, which takes the same arguments)."""

    run_ticks: Any

    axis_names: tuple[str, ...]
    tick: int
    params: Any  # StageParams or StepperParams: both have encoder.resolution
    _axes: np.ndarray
    _trace_buf: np.ndarray
    _trace_rows: int  # rows of _trace_buf filled since they were last taken
    _trace_chunks: list[np.ndarray]  # full buffers set aside, oldest first
    _trace_decimation: int
    _landing_decimation: int

    seed: int
    _maps: np.ndarray
    _map_x0: float
    _map_inv_dx: float
    _events: np.ndarray

    def run(self, n_ticks: int, stop_on_event: bool = False, rows_limit: int | None = None) -> list[Event]:
        """Advance the stage clock by up to n_ticks; returns the events, in order. With
        `rows_limit`, it also returns once that many trace rows have been recorded (a caller
        streaming them keeps its backlog bounded); where the clock stops changes nothing else."""
        events: list[Event] = []
        remaining = int(n_ticks)
        noise = self.params.encoder.reference_noise
        rows_left = rows_limit
        while remaining > 0:
            if self._nothing_moves():
                self.tick += remaining  # only the clock runs
                break
            end = len(self._trace_buf) if rows_left is None else min(len(self._trace_buf), self._trace_rows + rows_left)
            ran, n_ev, rows = self.run_ticks(
                self._axes, self.tick, remaining, self._maps, self._map_x0, self._map_inv_dx, noise,
                self.seed, self._events, self._trace_buf[self._trace_rows:end], self._trace_decimation,
                self._landing_decimation, stop_on_event)
            self.tick += ran
            remaining -= ran
            self._trace_rows += rows
            if self._trace_rows == len(self._trace_buf):  # full (the kernel must never get an empty one)
                self._set_trace_aside()
            if n_ev:
                events.extend(self._decode(self._events[:n_ev]))
                if stop_on_event:
                    break
            if rows_left is not None:
                rows_left -= rows
                if rows_left <= 0:
                    break
        return events

    def _nothing_moves(self) -> bool:
        """The hook for a stage whose kernel would only count the ticks: then run() just moves the clock."""
        return False

    def _decode(self, rows: np.ndarray) -> list[Event]:
        out: list[Event] = []
        for kind, axis_i, tick, a, b, c, d in rows.tolist():  # plain floats: quicker than numpy scalars
            axis = self.axis_names[int(axis_i)]
            zero = int(self._axes[int(axis_i)]["zero"])
            if kind == EventKind.MOVE_DONE:
                ended = int(d)  # control.REACHED, STOPPED or ABORTED
                out.append(MoveDone(axis, int(tick), int(a) - zero, int(b), int(c), stopped=ended != control.REACHED,
                                    aborted=ended == control.ABORTED))
            elif kind == EventKind.FAULT:
                out.append(FaultRaised(axis, int(tick), Fault(int(a)), int(b) - zero))
            elif kind == EventKind.PUSHED:
                out.append(Pushed(axis, int(tick), int(a) - zero))
        return out

    def move(self, axis: str, target_m: float) -> None:
        raise NotImplementedError

    def _index(self, axis: str) -> int:
        return commands.axis_number(self.axis_names, axis)

    def _rec(self, axis: str):
        return self._axes[self._index(axis)]

    def enable_trace(self, decimation: int, buffer_rows: int = 65536, landing: int = 0) -> None:
        """Record a trace row every `decimation` ticks (0 = off), and while an axis lands (from
        the end of its profile to its MOVE_DONE) every `landing` ticks too (0: no more
        often); read with take_trace()."""
        self._set_trace_aside()
        self._trace_decimation = int(decimation)
        self._landing_decimation = int(landing)
        self._trace_buf = np.zeros((buffer_rows if decimation else 1, 1 + TRACE_PER_AXIS * len(self.axis_names)))

    @property
    def trace_decimation(self) -> int:
        """A trace row every this many ticks (at ticks that are multiples of it); 0 = off."""
        return self._trace_decimation

    @property
    def landing_decimation(self) -> int:
        """While an axis lands, a trace row every this many ticks too; 0 = no more often."""
        return self._landing_decimation

    def run_for(self, seconds: float, stop_on_event: bool = False) -> list[Event]:
        return self.run(int(round(seconds / TS)), stop_on_event)

    def run_until_done(self, axis: str, timeout_s: float = 30.0) -> MoveDone:
        """Run until `axis` reports its move done; NotDone on a fault or timeout."""
        deadline = self.tick + int(timeout_s / TS)
        while self.tick < deadline:
            for event in self.run(deadline - self.tick, stop_on_event=True):
                if event.axis != axis:
                    continue
                if isinstance(event, MoveDone):
                    return event
                if isinstance(event, FaultRaised):
                    raise NotDone(f"axis {axis} faulted: {event.faults!r} at tick {event.tick}")
        raise NotDone(f"axis {axis} not done within {timeout_s} s of stage time")

    def move_and_wait(self, axis: str, target_m: float, timeout_s: float = 30.0) -> MoveDone:
        self.move(axis, target_m)
        return self.run_until_done(axis, timeout_s)

    @property
    def time_s(self) -> float:
        return self.tick * TS

    def state(self, axis: str) -> AxisState:
        """The axis' firmware state (status() without the rest)."""
        return AxisState(int(self._rec(axis)["state"]))

    def true_position_m(self, axis: str) -> float:
        rec = self._rec(axis)
        return float(rec["x"] - rec["ref_zero"])

    def _set_trace_aside(self) -> None:
        if self._trace_rows:
            self._trace_chunks.append(self._trace_buf[:self._trace_rows].copy())
            self._trace_rows = 0

    @property
    def trace_rows(self) -> int:
        """Trace rows recorded since the last take_trace()."""
        return self._trace_rows + sum(len(chunk) for chunk in self._trace_chunks)

    def take_trace_array(self) -> np.ndarray:
        """The trace recorded since the last take, as the kernel wrote it: a row per sample,
        the tick, then per axis TRACE_FIELDS in the firmware's raw coordinates (before set-zero:
        see zeros())."""
        data = np.concatenate(self._trace_chunks + [self._trace_buf[:self._trace_rows]])
        self._trace_chunks, self._trace_rows = [], 0
        return data

    def zeros(self, axis: str) -> tuple[int, float]:
        """Where set-zero put the axis' zero: (encoder counts, metres of the reference sensor)."""
        rec = self._rec(axis)
        return int(rec["zero"]), float(rec["ref_zero"])

    def take_trace(self) -> dict[str, np.ndarray]:
        """The trace recorded since the last call: {'tick': ..., 'X.encoder': ..., ...}.

        Positions in metres from zero (encoder in counts), voltage in V, state as AxisState.
        """
        data = self.take_trace_array()
        out: dict[str, np.ndarray] = {"tick": data[:, 0].astype(np.int64)}
        res = self.params.encoder.resolution
        for i, axis in enumerate(self.axis_names):
            zero, ref_zero = self.zeros(axis)
            cols = data[:, 1 + i * TRACE_PER_AXIS: 1 + (i + 1) * TRACE_PER_AXIS]
            for j, name in enumerate(TRACE_FIELDS):
                out[f"{axis}.{name}"] = cols[:, j]
            out[f"{axis}.target"] = cols[:, 0] - zero * res
            out[f"{axis}.profile"] = cols[:, 1] - zero * res
            out[f"{axis}.reference"] = cols[:, 2] - ref_zero
            out[f"{axis}.encoder"] = cols[:, 3].astype(np.int64) - zero
            out[f"{axis}.state"] = cols[:, 6].astype(np.int64)
        return out


class Stage(StageBase):
    run_ticks = staticmethod(run_ticks)

    def __init__(self, seed: int = 0, params: StageParams | None = None, axes: tuple[str, ...] = AXES):
        use_source_keyed_cache()  # before its kernels first run
        self.params = params or StageParams()
        self.seed = int(seed)
        self.axis_names = tuple(axes)
        self.tick = 0
        self._axes = new_axes(self.params, len(axes))
        maps = [coulomb_map(self.params.friction, self.params.travel, self.seed, i, self.params.mechanics(i))
                for i in range(len(axes))]
        self._map_x0, step = maps[0][0], maps[0][1]
        self._map_inv_dx = 1.0 / step
        self._maps = np.ascontiguousarray(np.stack([m[2] for m in maps]))
        self._events = np.zeros((64, EVENT_COLUMNS))
        self._trace_buf = np.zeros((1, 1 + TRACE_PER_AXIS * len(axes)))
        self._trace_decimation = 0
        self._landing_decimation = 0
        self._trace_rows = 0  # rows of _trace_buf filled since they were last taken
        self._trace_chunks: list[np.ndarray] = []  # full buffers set aside, oldest first
        if self.params.friction_enabled:  # at power-up the bristles already hold the rod's washboard force
            centre = int(round(-self._map_x0 * self._map_inv_dx))
            self._axes["z"] = self._maps[:, 2, centre] / self.params.friction.sigma0
        self._power_up = self._axes.copy()

    def reset(self) -> None:
        """Back to the seed's power-up state: tick 0, firmware defaults, trace off and emptied
        (the friction maps are the seed's and never change, so they are kept: much quicker
        than a new Stage)."""
        self.tick = 0
        self._axes[:] = self._power_up
        self._events[:] = 0
        self.enable_trace(0)
        self._trace_chunks, self._trace_rows = [], 0

    # ---- commands (the acceptance rules are the firmware's: firmware/commands.py) -------

    def move(self, axis: str, target_m: float) -> None:
        commands.move(self._axes, self._index(axis), axis, target_m, self.params.travel.soft_limit, self.tick)

    def stop(self, axis: str | None = None) -> None:
        for name in [axis] if axis else self.axis_names:
            commands.stop(self._rec(name))

    def estop(self) -> list[MoveDone]:
        """Drive off on every axis; returns the moves it ended (aborted)."""
        ended = [self._aborted(name) for name in self.axis_names if commands.is_busy(self._rec(name))]
        for i in range(len(self.axis_names)):
            commands.estop(self._axes[i])
        return ended

    def clear(self, axis: str) -> list[MoveDone]:
        """Leave any state (FAULT, ESTOP, OPEN_LOOP, even a move) and hold here; returns
        the move it ended (aborted), if one was under way."""
        rec = self._rec(axis)
        ended = [self._aborted(axis)] if commands.is_busy(rec) else []
        commands.clear(rec)
        return ended

    def _aborted(self, axis: str) -> MoveDone:
        """The end of axis' move, cut short by a command now (between two samples)."""
        rec = self._rec(axis)
        return MoveDone(axis, self.tick, self.encoder_counts(axis), self.tick - int(rec["move_tick"]),
                        int(rec["ft_loops"]), stopped=True, aborted=True)

    def set_zero(self, axis: str) -> None:
        commands.set_zero(self._rec(axis), axis)

    def set_profile(self, axis: str, accel: float, vmax: float) -> None:
        commands.set_profile(self._rec(axis), axis, accel, vmax, self.params.profile)

    def set_controller(self, axis: str, name: str) -> None:
        commands.set_controller(self._rec(axis), axis, name)

    def set_smc(self, axis: str, p1: float, p2: float, mu: float, d: float) -> None:
        commands.set_smc(self._rec(axis), p1, p2, mu, d, self.params.smc.kappa, TS)

    def set_pid(self, axis: str, kp: float, ki: float, kd: float) -> None:
        commands.set_pid(self._rec(axis), kp, ki, kd)

    def open_loop(self, axis: str, volts: float, ticks: int) -> None:
        """Drive test: `volts` for `ticks` samples with no feedback, then 0 V until clear()."""
        commands.open_loop(self._rec(axis), axis, volts, ticks, self.params.firmware.open_loop_max_ticks)

    def push(self, axis: str, force_n: float, duration_s: float) -> None:
        """A hand pushing the stage with force_n newtons for duration_s."""
        rec = self._rec(axis)
        rec["f_ext"] = float(force_n)
        rec["push_ticks"] = max(1, int(round(duration_s / TS)))

    # ---- readings -------------------------------------------------------------

    def encoder_counts(self, axis: str) -> int:
        rec = self._rec(axis)
        return int(np.floor(rec["x"] / rec["resolution"] + 0.5)) - int(rec["zero"])

    def position_m(self, axis: str) -> float:
        """The encoder reading, in metres."""
        return self.encoder_counts(axis) * self.params.encoder.resolution

    def reference_m(self, axis: str) -> float:
        """The reference sensor (interferometer): true position with nm noise, at this tick."""
        i = self._index(axis)
        rec = self._axes[i]
        noise = self.params.encoder.reference_noise * reference_noise(self.seed, i, self.tick)
        return float(rec["x"] - rec["ref_zero"] + noise)

    def status(self, axis: str) -> AxisSnapshot:
        rec = self._rec(axis)
        return AxisSnapshot(axis, self.tick, AxisState(int(rec["state"])), Fault(int(rec["faults"])),
                          Controller(int(rec["ctrl"])), self.encoder_counts(axis),
                          int(round(rec["target"] / rec["resolution"])) - int(rec["zero"]))

    def is_quiescent(self) -> bool:
        """True when no axis is busy (moving, settling, pushed, driven open loop) and all are at rest:
        then time can pass without anything changing but the clock and sensor noise."""
        return quiescent(self._axes)

    def smc_gains(self, axis: str) -> tuple[float, float, float, float]:
        """(p1, p2, mu, d) as the firmware has them."""
        rec = self._rec(axis)
        return float(rec["p1"]), float(rec["p2"]), float(rec["mu"]), float(rec["d"])

    def pid_gains(self, axis: str) -> tuple[float, float, float]:
        """(kp, ki, kd) as the firmware has them."""
        rec = self._rec(axis)
        return float(rec["kp"]), float(rec["ki"]), float(rec["kd"])

    def axis_records(self) -> np.ndarray:
        """A copy of every axis' firmware record (state, profile, gains, controller memory),
        one row per axis: to compare the state of two stages, or of one before and after."""
        return self._axes.copy()

    def voltage(self, axis: str) -> float:
        return float(self._rec(axis)["u"])


@functools.cache  # once per process
def load_kernels() -> None:
    """Load (or compile) every numba kernel now: each one is loaded on its first call,
    which takes milliseconds, so a server does this before the first command comes."""
    stage = Stage(seed=0)
    axis = stage.axis_names[0]
    stage.open_loop(axis, 0.0, 1)
    stage.run(2)
    stage.is_quiescent()
    stage.clear(axis)
    stage.move(axis, 1e-6)
    stage.run(2)
    stage.stop(axis)
    stage.estop()
    stage.clear(axis)


__all__ = [
    "AxisSnapshot", "Event", "FaultRaised", "MoveDone", "NotDone", "Pushed", "Rejected", "Stage", "load_kernels",
]
