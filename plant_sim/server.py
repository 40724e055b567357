"""The simulated stage as a server: runs the Stage in batches, applies the commands that
came in at the batch boundaries, sends what the firmware says (acks, events as soon as
they happen, periodic status) and streams the telemetry.

Everything is stamped with the stage clock. Commands are applied between batches; a
command that finds the stage quiescent (at rest, nothing but the clock changing) gives
the same result whenever it arrives, so the same seed gives the same results over any
transport and however busy the host is.
"""

from __future__ import annotations

import queue
import threading
import time
from concurrent.futures import Future

from .can_node import StageNode
from .pacing import Pacer, parse_speed
from .stage import Stage, load_kernels
from .telemetry_port import TelemetryPort

BATCH_TICKS = 1024  # while busy: ~0.3 ms of wall time, the command latency then
IDLE_BATCH_TICKS = 1024  # while quiescent
REPLY_BATCH_TICKS = 128  # right after an event, while the host is likely to answer it: ~40 us
REPLY_WINDOW_S = 1e-3  # ... for at most this long, or until a frame comes (polling meanwhile if idle)
TELEMETRY_EVERY_S = 20e-3  # trace rows go out at least this often (each write wakes the reader)
TELEMETRY_FRAMES = 2048  # ... and as soon as this many are due, to stay well within the port's backlog
STATUS_EVERY_S = 1e-3  # faster than real time: periodic status at most this often in wall time (a real bus
# could carry no more); a skipped period shows as a gap in STATUS.cycle
MAX_WAIT_S = 0.02


class Server:
    def __init__(self, stage: Stage, transport, *, speed: str = "max", idle_speed: float = 1000.0,
                 telemetry: TelemetryPort | None = None):
        load_kernels()  # before anyone talks to us: the first command would wait for them
        self.stage, self.transport, self.telemetry = stage, transport, telemetry
        self.node = StageNode(stage, telemetry=telemetry is not None)
        self.pacer = Pacer(parse_speed(speed), idle_speed)
        self.flat_out = self.pacer.speed is None
        factor = self.pacer.speed
        self._status_capped = factor is None or factor > 1.0  # at real time or slower, every period goes
        self._busy = True
        self._reply_until = float("-inf")  # short batches until then: an answer is expected
        self._status_tick: int | None = None  # when the next periodic status is due
        self._status_sent = float("-inf")
        self._telemetry_sent = float("-inf")
        self._calls: queue.SimpleQueue = queue.SimpleQueue()

    def serve(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.step()
        self._send_telemetry(time.monotonic(), force=True)

    def call(self, fn) -> Future:
        """Run fn(stage) in the server's thread between two batches (a hand pushing the
        stage, say): the only safe way for another thread to touch the Stage."""
        future: Future = Future()
        self._calls.put((fn, future))
        return future

    def step(self) -> None:
        while not self._calls.empty():
            fn, future = self._calls.get()
            try:
                future.set_result(fn(self.stage))
            except Exception as err:  # handed back to the caller
                future.set_exception(err)
        now = time.monotonic()
        self._busy = not self.stage.is_quiescent()
        budget, wait = self.pacer.budget(self.stage.tick, self._busy, now)
        if budget and self.flat_out and self.telemetry is not None and self.telemetry.holding(now):
            budget, wait = 0, 0.2e-3  # let the telemetry reader catch up
        if not budget and now < self._reply_until:
            wait = 0.0  # the host's answer to an event is due: poll for it (a sleeping server wakes late)
        elif not budget:
            self._send_telemetry(now, force=True)  # before waiting, not once a command has come
        frames = self.transport.receive(0.0 if budget else min(max(wait, 0.0), MAX_WAIT_S))
        if frames:
            self.pacer.heard(now)
            self._reply_until = float("-inf")
            self.transport.send([reply for frame in frames for reply in self.node.handle(frame)])
            self._busy = True  # a command may have set something going
        if budget:
            self._run(budget, now)
            self._send_telemetry(now, force=False)

    def _run(self, budget: int, now: float) -> None:
        n = min(budget, REPLY_BATCH_TICKS if now < self._reply_until else BATCH_TICKS if self._busy else IDLE_BATCH_TICKS)
        divider = self.node.status_divider
        if divider:
            if self._status_tick is None or self._status_tick <= self.stage.tick:
                self._status_tick = (self.stage.tick // divider + 1) * divider
            n = min(n, self._status_tick - self.stage.tick)
        events = self.stage.run(n, stop_on_event=True)
        if events:
            self.transport.send(self.node.event_frames(events))
            self._reply_until = time.monotonic() + REPLY_WINDOW_S
        if divider and self.stage.tick >= self._status_tick:
            self._status_tick = None
            if not self._status_capped or now - self._status_sent >= STATUS_EVERY_S:
                self._status_sent = now
                self.transport.send(self.node.status_frames())

    def _send_telemetry(self, now: float, force: bool) -> None:
        """The stage's trace rows to the port (with a port, the trace is the port's): when
        forced (before waiting, at the end), when many are due, and at least every
        TELEMETRY_EVERY_S. A forced call also hands on the port's backlog."""
        if self.telemetry is None:
            return
        rows = self.stage.trace_rows
        if rows and (force or rows >= TELEMETRY_FRAMES or now - self._telemetry_sent >= TELEMETRY_EVERY_S):
            self._telemetry_sent = now
            self.telemetry.send(self.stage.take_trace(), now)
        elif force:
            self.telemetry.flush(now)


__all__ = ["Server"]
