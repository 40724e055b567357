"""Shared harness: a simulated stage on a virtual bus, the rig's StageClient with a
LockstepClock attached as rig/connection.py does, and a forger bus on the same channel."""
from __future__ import annotations

import itertools

import can

from drivers import StageClient, protocol
from plant_sim.bench import sim_protocol
from plant_sim.bench.in_process import InProcessStage
from rig.lockstep import LockstepClock

_n = itertools.count()
MOVE_ID = protocol.message("MOVE").frame_id
PONG_ID = protocol.message("PONG").frame_id
CTRL_ID = sim_protocol.CONTROL.frame_id
CLOCK_ID = sim_protocol.CLOCK.frame_id


def frame(name, **fields):
    return protocol.encode(name, scaling=False, **fields)


def forged_done(axis, seq, position, tick, settle_ticks=5, stopped=0, aborted=0):
    return [frame("MOVE_DONE", axis=axis, seq=seq, fine_tune_loops=0, stopped=stopped, aborted=aborted,
                  position=position),
            frame("MOVE_DONE_TIME", seq_low=seq & 0xFF, settle_ticks=settle_ticks, tick=tick & protocol.CLOCK_MASK)]


def control(**fields):
    return sim_protocol.encode(sim_protocol.CONTROL, **fields)


class Bench:
    def __init__(self, lockstep=True, telemetry=False, seed=0, wrap=None):
        self.channel = f"hostile-{next(_n)}"
        self.sim = InProcessStage(channel=self.channel, seed=seed, telemetry=telemetry)
        if wrap is not None:
            self.sim.server.transport = wrap(self.sim.server.transport)
        self.sim.start()
        self.client = StageClient(can.Bus(interface="virtual", channel=self.channel))
        self.clock = None
        if lockstep:
            self.clock = LockstepClock(self.client)
            self.clock.start()
            self.client.before_blocking = self.clock.run_to_event
        self.forger = can.Bus(interface="virtual", channel=self.channel)
        self.listeners = []
        self.notifier = can.Notifier(self.forger, [], timeout=0.05)

    def listen(self, fn):
        class L(can.Listener):
            def on_message_received(self, msg):
                fn(msg)
        self.notifier.add_listener(L())

    def send(self, *frames):
        for f in frames:
            self.forger.send(f)

    def close(self):
        self.notifier.stop()
        self.forger.shutdown()
        self.client.close()
        self.client.bus.shutdown()
        self.sim.stop()


class DropOnce:
    """A glitching link: the stage's first frame matching `pred` is lost (the rest go through)."""

    def __init__(self, inner, pred):
        self.inner, self.pred, self.dropped = inner, pred, []
        self.endpoints, self.wakes_on_writable = inner.endpoints, inner.wakes_on_writable

    def receive(self, timeout, writable=None):
        return self.inner.receive(timeout, writable)

    def send(self, frames):
        kept = []
        for f in frames:
            if not self.dropped and self.pred(f):
                self.dropped.append(f)
            else:
                kept.append(f)
        self.inner.send(kept)

    def close(self):
        self.inner.close()
