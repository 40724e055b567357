"""The simulated stage on python-can's virtual bus, served by a thread of this process:
for tests and notebooks.

    with InProcessStage(channel="bench", seed=0) as sim:
        client = StageClient(can.Bus(interface="virtual", channel="bench"))
"""

from __future__ import annotations

import threading

import can

from ..model.any_stage import AnyStage
from ..model.stage import Stage
from .server import Server
from .telemetry_port import TelemetryPort
from .transports import BusTransport, LossyTransport


class InProcessStage:
    def __init__(self, channel: str = "stagerig", seed: int = 0, *, speed: str = "max", idle_speed: float = 1000.0,
                 drop_rate: float = 0.0, telemetry: bool = False, stage: AnyStage | None = None):
        self.channel = channel
        stage = stage or Stage(seed=seed)
        transport = BusTransport(can.Bus(interface="virtual", channel=channel), channel)
        self.transport = LossyTransport(transport, drop_rate, seed) if drop_rate else transport
        self.telemetry = TelemetryPort(stage.axis_names) if telemetry else None
        self.server = Server(stage, self.transport, speed=speed, idle_speed=idle_speed, telemetry=self.telemetry)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.server.serve, args=(self._stop,), name=f"plant-sim {channel}",
                                        daemon=True)

    @property
    def stage(self) -> AnyStage:
        """The server's stage (a new one after a reset): touch it only through call()."""
        return self.server.stage

    @property
    def node(self):
        return self.server.node

    def call(self, fn, timeout_s: float = 10.0):
        """fn(stage) run by the server thread between batches; returns its result."""
        return self.server.call(fn).result(timeout_s)

    def start(self) -> InProcessStage:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        self.transport.close()
        if self.telemetry is not None:
            self.telemetry.close()

    def __enter__(self) -> InProcessStage:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["InProcessStage"]
