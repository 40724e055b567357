"""Where the simulated stage's CAN frames go: any python-can bus (virtual, socketcan),
or slcan adapters on pseudo-ttys sharing one simulated bus. Each has
receive(timeout, writable=None) -> frames for the stage, send(frames) and close().
`writable`: a file descriptor (the telemetry pty with a backlog) whose room to write also
ends the wait, where the transport can wait on it (`wakes_on_writable`).
"""

from __future__ import annotations

import select
import time

import can
import numpy as np

from .slcan_adapter import SlcanAdapter

_DRAIN = 256  # frames taken per receive at most


class BusTransport:
    """A python-can bus: the stage is one node on it."""

    wakes_on_writable = False  # python-can's recv waits on its bus alone

    def __init__(self, bus: can.BusABC, name: str):
        self.bus = bus
        self.endpoints = [name]
        self.send_errors = 0

    def receive(self, timeout: float, writable: int | None = None) -> list[can.Message]:
        if not timeout:
            time.sleep(0)  # between batches, let this process' other threads (an in-process client) have the GIL
        msg = self.bus.recv(timeout)
        out = []
        while msg is not None:
            out.append(msg)
            if len(out) >= _DRAIN:
                break
            msg = self.bus.recv(0)
        return out

    def send(self, frames: list[can.Message]) -> None:
        for msg in frames:
            try:
                self.bus.send(msg)
            except can.CanError:  # a full queue: the frame is lost, as on a busy bus
                self.send_errors += 1

    def close(self) -> None:
        self.bus.shutdown()


class SlcanTransport:
    """`ports` slcan adapters on one simulated bus: what one host sends, the stage and the
    other hosts see; what the stage sends, every host sees."""

    wakes_on_writable = True

    def __init__(self, ports: int = 2):
        self.adapters = [SlcanAdapter(serial_number=f"{i + 1:04d}") for i in range(ports)]
        self.endpoints = [a.path for a in self.adapters]
        self._fds = {a.port.fileno(): a for a in self.adapters}

    def receive(self, timeout: float, writable: int | None = None) -> list[can.Message]:
        ready, _, _ = select.select(list(self._fds), [] if writable is None else [writable], [], max(0.0, timeout))
        out = []
        for fd in ready:
            sender = self._fds[fd]
            frames = sender.receive()
            for other in self.adapters:
                if other is not sender:
                    other.deliver(frames)
            out += frames
        return out

    def send(self, frames: list[can.Message]) -> None:
        if frames:
            for adapter in self.adapters:
                adapter.deliver(frames)

    def close(self) -> None:
        for adapter in self.adapters:
            adapter.close()


class LossyTransport:
    """Fault injection: drops a fraction of the frames in both directions, seeded."""

    def __init__(self, inner, drop_rate: float, seed: int = 0):
        self.inner, self.drop_rate = inner, drop_rate
        self.endpoints = inner.endpoints
        self.wakes_on_writable = inner.wakes_on_writable
        self._rng = np.random.default_rng([seed, 0xD209])
        self.dropped = 0

    def _keep(self, frames: list[can.Message]) -> list[can.Message]:
        if not frames:
            return frames
        kept = [f for f, r in zip(frames, self._rng.random(len(frames))) if r >= self.drop_rate]
        self.dropped += len(frames) - len(kept)
        return kept

    def receive(self, timeout: float, writable: int | None = None) -> list[can.Message]:
        return self._keep(self.inner.receive(timeout, writable))

    def send(self, frames: list[can.Message]) -> None:
        self.inner.send(self._keep(frames))

    def close(self) -> None:
        self.inner.close()


__all__ = ["BusTransport", "LossyTransport", "SlcanTransport"]
