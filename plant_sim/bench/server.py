"""The simulated stage as a server: runs the Stage in batches, applies the commands that
came in at the batch boundaries, sends what the firmware says (acks, events as soon as
they happen, periodic status) and streams the telemetry.

Everything is stamped with the stage clock. Commands are applied between batches. Free
running (the default), a command lands at whatever tick the stage has reached when it
comes, which depends on the host's timing. In lockstep (simulator.dbc, the rig's own
runs) the clock runs only as far as the host grants, so every command lands at a tick
fixed by the command sequence alone: the same seed gives the same results, ticks
included, over any transport and however busy the host is.
"""

from __future__ import annotations

import queue
import threading
import time
from concurrent.futures import Future

from drivers.protocol import AxisState

from ..model.any_stage import AnyStage
from ..model.stage import load_kernels
from . import sim_protocol
from .can_node import StageNode
from .pacing import Grant, Pacer, parse_speed
from .telemetry_port import TelemetryPort

BATCH_TICKS = 1024  # while busy: ~0.3 ms of wall time, the command latency then
IDLE_BATCH_TICKS = 1024  # while quiescent
REPLY_BATCH_TICKS = 128  # right after an event, while the host is likely to answer it: ~40 us
REPLY_WINDOW_S = 1e-3  # ... for at most this long, or until a frame comes (polling meanwhile if idle)
LOCKSTEP_BATCH_TICKS = 1 << 15  # in lockstep, at most ~10 ms of wall time (both axes moving): frames still
# heard that often (a retried SIM_CONTROL, an ESTOP), and a batch's trace rows at most TELEMETRY_FRAMES
TELEMETRY_EVERY_S = 20e-3  # trace rows go out at least this often (each write wakes the reader)
TELEMETRY_FRAMES = 2048  # ... and as soon as this many are due, to stay well within the port's backlog
STATUS_EVERY_S = 1e-3  # faster than real time: periodic status at most this often in wall time (a real bus
# could carry no more); a skipped period shows as a gap in STATUS.cycle
MAX_WAIT_S = 0.02
BACKLOG_POLL_S = 0.2e-3  # while telemetry waits for the pty (a landing's frames come in one burst), on a
# transport that cannot also wake when the pty has room (python-can's buses); over slcan it wakes then


class Server:
    def __init__(self, stage: AnyStage, transport, *, speed: str = "max", idle_speed: float = 1000.0,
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
        self.lockstep = False  # the host grants the clock (SIM_CONTROL)
        self._grant: Grant | None = None  # in lockstep: how far it may run now, None when stopped
        # the last SIM_CONTROL, the SIM_SEED before its answer, and its answer's event flag (None: still running)
        self._last_control: tuple[bytes, list, bool | None] | None = None
        self._held = False  # the last SIM_CONTROL did not come after the MOVEs it said (its answer says so)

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
        if self.lockstep:
            budget, wait = (self._grant.until - self.stage.tick, 0.0) if self._grant else (0, MAX_WAIT_S)
        else:
            budget, wait = self.pacer.budget(self.stage.tick, self._busy, now)
        if budget and (self.flat_out or self.lockstep) and self.telemetry is not None and self.telemetry.holding(now):
            budget, wait = 0, 0.2e-3  # let the telemetry reader catch up
        if not budget and now < self._reply_until and not self.lockstep:
            wait = 0.0  # the host's answer to an event is due: poll for it (a sleeping server wakes late)
            # (not in lockstep: the clock waits for the host anyway, and a spinning server takes
            # the core the host needs to answer)
        writable = None  # the telemetry pty, while its backlog waits for room there
        if not budget and not (now < self._reply_until and not self.lockstep):
            self._send_telemetry(now, force=True)  # before waiting, not once a command has come
            if self.telemetry is not None and self.telemetry.backlog:
                if self.transport.wakes_on_writable:  # the pty takes ~12 KiB at a time: the rest as soon as it can
                    writable = self.telemetry.port.fileno()
                else:
                    wait = min(wait, BACKLOG_POLL_S)
        frames = self.transport.receive(0.0 if budget else min(max(wait, 0.0), MAX_WAIT_S), writable)
        if frames:
            self.pacer.heard(now)
            self._reply_until = float("-inf")
            self.transport.send([reply for frame in frames for reply in self._handle(frame)])
            self._busy = True  # a command may have set something going
            if self.lockstep:  # granted (or stopped) just now
                budget = self._grant.until - self.stage.tick if self._grant else 0
        if budget:
            events = self._run(budget, now)
            self._send_telemetry(now, force=False)
            if self._grant is not None:
                over, event = self._grant.ends(self.stage, events)
                if over:
                    self._stopped(self._grant, event)

    def _handle(self, frame) -> list:
        control = sim_protocol.decode(frame)
        if control is None or frame.arbitration_id != sim_protocol.CONTROL.frame_id:
            return self.node.handle(frame)
        data = bytes(frame.data)
        if self._last_control is not None and self._last_control[0] == data:  # a retry: the answer again
            _, seed, event = self._last_control
            if event is None:  # the clock still runs to it
                return [sim_protocol.encode(sim_protocol.CLOCK, seq=control["seq"], lockstep=1, running=1,
                                            tick=min(self.stage.tick, sim_protocol.UNTIL_MAX))]
            return seed + [self._clock_frame(control["seq"], event)]  # (the clock has not moved since: as then)
        taken, self.node.moves_taken = self.node.moves_taken, 0
        self._held = bool(control["moves"]) and taken != control["moves"]
        seed = []  # a reset says which seed the stage is drawn from (SIM_SEED), before its SIM_CLOCK
        if control["reset"] and not self._held:
            self._reset()
            seed = [sim_protocol.encode(sim_protocol.SEED, seed=self.stage.seed & 0xFFFFFFFF)]
        self._last_control = (data, seed, None)
        if not self._held:  # (held: nothing changes, the clock included)
            self.lockstep = bool(control["lockstep"])
        self._grant = None
        if self.lockstep and not self._held:
            self._grant = Grant.asked(self.stage, control["until"], bool(control["stop_on_event"]),
                                      control["trace_rows"], control["seq"])
            if self._grant is not None:
                return seed
        self._last_control = (data, seed, False)  # a retry hears the seed again too
        return seed + [self._clock_frame(control["seq"], event=False)]

    def _stopped(self, grant: Grant, event: bool) -> None:
        """The granted time has run (or an event stopped it): the telemetry up to here, then the answer."""
        self._grant = None
        self._send_telemetry(time.monotonic(), force=True)
        if self._last_control is not None:
            self._last_control = (self._last_control[0], self._last_control[1], event)
        self.transport.send([self._clock_frame(grant.seq, event)])

    def _clock_frame(self, seq: int, event: bool):
        """SIM_CLOCK: where the clock stands, and which axes are busy there (each as a STATUS would say)."""
        busy = sum(1 << i for i, axis in enumerate(self.stage.axis_names)
                   if self.stage.state(axis) in (AxisState.MOVING, AxisState.SETTLING))
        return sim_protocol.encode(sim_protocol.CLOCK, seq=seq, lockstep=int(self.lockstep), event=int(event),
                                   busy=busy, held=int(self._held), tick=min(self.stage.tick, sim_protocol.UNTIL_MAX))

    def _reset(self) -> None:
        """Back to the seed's power-up state: the stage and the firmware's memory, telemetry not yet sent dropped."""
        self.stage.reset()
        self.node = StageNode(self.stage, telemetry=self.telemetry is not None)
        self._status_tick = None
        if self.telemetry is not None:
            self.telemetry.discard()

    def _run(self, budget: int, now: float) -> list:
        if self.lockstep:  # the host waits for the grant's end: no one to answer sooner, so long batches
            n, rows_limit = min(budget, LOCKSTEP_BATCH_TICKS), TELEMETRY_FRAMES
        else:
            n, rows_limit = min(budget, REPLY_BATCH_TICKS if now < self._reply_until else BATCH_TICKS if self._busy
                                else IDLE_BATCH_TICKS), None
        divider = self.node.status_divider
        status_due = None  # the tick of the next STATUS frames, when they are sent
        if divider:
            if self._status_tick is None or self._status_tick <= self.stage.tick:
                self._status_tick = (self.stage.tick // divider + 1) * divider
            status_due = self._status_tick
            n = min(n, status_due - self.stage.tick)
        events = self.stage.run(n, stop_on_event=True, rows_limit=rows_limit)
        if events:
            self.transport.send(self.node.event_frames(events))
            self._reply_until = time.monotonic() + REPLY_WINDOW_S
        if status_due is not None and self.stage.tick >= status_due:
            self._status_tick = None
            if not self._status_capped or now - self._status_sent >= STATUS_EVERY_S:
                self._status_sent = now
                self.transport.send(self.node.status_frames())
        return events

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
