"""Sorts the stage's frames for the client's blocking calls. It runs on the
can.Notifier's thread: it only decodes, stores and wakes the waiting calls."""

from __future__ import annotations

import threading
import time

import can

from . import protocol
from .errors import ProtocolError, StageError
from .protocol import AXES, CLOCK_MASK, COUNT_M, TICK_S, AxisState, Fault
from .results import AxisStatus, MoveResult

_HALVES_KEPT = 64  # first halves of two-frame messages waiting for their second


class FrameRouter(can.Listener):
    def __init__(self):
        self.changed = threading.Condition()
        self.arrivals = 0  # frames routed so far: orders events against commands
        self.done: dict[str, MoveResult] = {}  # latest per axis
        self.faults: dict[str, tuple[int, Fault, AxisState]] = {}  # axis -> (arrival, bits, state)
        self.status: dict[str, AxisStatus] = {}  # latest per axis
        self.status_count = dict.fromkeys(AXES, 0)
        self.pushed: dict[str, int] = {}  # axis -> counts where a hand left it
        self.clock = 0  # the stage clock, extended to 64 bits from the 32 most frames carry
        self.clock_heard = float("-inf")  # time.monotonic() when a clock value last came
        self.error: StageError | None = None  # raised by the next waiting call
        self._replies: dict[tuple, object] = {}  # what the client waits for: key -> value once it came
        self._half_done: dict[int, dict] = {}
        self._half_status: dict[tuple[str, int], dict] = {}
        self._handlers = {protocol.message(name).frame_id: handler for name, handler in (
            ("ACK", self._ack), ("PONG", self._pong), ("MOVE_DONE", self._move_done),
            ("MOVE_DONE_TIME", self._move_done_time), ("STATUS", self._status),
            ("STATUS_CLOCK", self._status_clock), ("FAULT", self._fault), ("PUSHED", self._pushed))}

    # ---- the Notifier's side ----------------------------------------------------
    def on_message_received(self, msg: can.Message) -> None:
        handler = self._handlers.get(msg.arbitration_id)
        if handler is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return  # commands of other clients, other nodes
        with self.changed:
            self.arrivals += 1
            try:
                handler(protocol.decode(msg)[1])
            except Exception as err:  # a frame the stage should never have sent
                self.error = ProtocolError(f"malformed frame from the stage: {msg} ({err})")
            self.changed.notify_all()

    def on_error(self, exc: Exception) -> None:
        with self.changed:
            self.error = StageError(f"receiving from the CAN bus failed: {exc}")
            self.changed.notify_all()

    def _axis(self, number: int) -> str:
        if number >= len(AXES):
            raise ValueError(f"no axis {number}")
        return AXES[number]

    def _extend(self, low: int) -> int:
        """The full stage clock for its low 32 bits: the value nearest to the last one heard."""
        delta = (low - self.clock) & CLOCK_MASK
        full = self.clock + (delta - (1 << 32) if delta >= 1 << 31 else delta)
        self.clock, self.clock_heard = max(self.clock, full), time.monotonic()
        return full

    def _ack(self, f: dict) -> None:
        key = ("ACK", f["command"], f["seq"])
        if key in self._replies:
            self._replies[key] = f["code"]

    def _pong(self, f: dict) -> None:
        self.clock, self.clock_heard = f["tick"], time.monotonic()
        key = ("PONG", f["seq"])
        if key in self._replies:
            self._replies[key] = f["tick"]

    def _keep_half(self, store: dict, key, fields: dict) -> None:
        if len(store) >= _HALVES_KEPT:
            store.pop(next(iter(store)))
        store[key] = fields

    def _move_done(self, f: dict) -> None:
        self._axis(f["axis"])
        self._keep_half(self._half_done, f["seq"] & 0xFF, f)

    def _move_done_time(self, f: dict) -> None:
        first = self._half_done.pop(f["seq_low"], None)
        if first is None:
            return  # its MOVE_DONE was lost: wait_done asks again
        axis = self._axis(first["axis"])
        self.done[axis] = MoveResult(
            axis=axis, seq=first["seq"], position_counts=first["position"], position_m=first["position"] * COUNT_M,
            settle_ticks=f["settle_ticks"], settle_time_s=f["settle_ticks"] * TICK_S,
            fine_tune_loops=first["fine_tune_loops"], stopped=bool(first["stopped"]), tick=self._extend(f["tick"]),
            aborted=bool(first["aborted"]))

    def _status(self, f: dict) -> None:
        self._keep_half(self._half_status, (self._axis(f["axis"]), f["cycle"]), f)

    def _status_clock(self, f: dict) -> None:
        axis = self._axis(f["axis"])
        first = self._half_status.pop((axis, f["cycle"]), None)
        if first is None:
            return
        self.status[axis] = AxisStatus(
            axis=axis, tick=self._extend(f["tick"]), state=AxisState(first["state"]), faults=Fault(first["faults"]),
            position_counts=first["position"], position_m=first["position"] * COUNT_M, rejected_frames=f["rejected"])
        self.status_count[axis] += 1

    def _fault(self, f: dict) -> None:
        self._extend(f["tick"])
        self.faults[self._axis(f["axis"])] = (self.arrivals, Fault(f["faults"]), AxisState(f["state"]))

    def _pushed(self, f: dict) -> None:
        self.pushed[self._axis(f["axis"])] = f["position"]

    # ---- the client's side ------------------------------------------------------
    def expect(self, key: tuple) -> None:
        with self.changed:
            self._replies[key] = None

    def forget(self, key: tuple) -> None:
        with self.changed:
            self._replies.pop(key, None)

    def reply(self, key: tuple):
        return self._replies.get(key)

    def wait(self, ready, timeout: float):
        """ready()'s first value that is not None, or None after timeout seconds.
        Raises what the Notifier's thread ran into meanwhile."""
        deadline = time.monotonic() + timeout
        with self.changed:
            while True:
                if self.error is not None:
                    error, self.error = self.error, None
                    raise error
                value = ready()
                if value is not None:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.changed.wait(left)


__all__ = ["FrameRouter"]
