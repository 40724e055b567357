"""The reference sensor a plan scores against (ctx.reference), read from the telemetry
history (drivers.telemetry) at a stage tick, interpolated between the frames either side."""

from __future__ import annotations

from drivers.protocol import COUNT_M
from drivers.telemetry import TelemetryHistory


class TelemetryReference:
    """The reference sensor as carried in the telemetry (the simulator's interferometer)."""

    def __init__(self, telemetry: TelemetryHistory):
        self.telemetry = telemetry

    def read(self, axis: str, at_tick: int) -> float:
        return self.telemetry.at(at_tick, f"{axis}.reference")


class EncoderReference:
    """No interferometer on this bench: score against the stage's own encoder."""

    def __init__(self, telemetry: TelemetryHistory, resolution_m: float = COUNT_M):
        self.telemetry, self.resolution = telemetry, resolution_m

    def read(self, axis: str, at_tick: int) -> float:
        return self.telemetry.at(at_tick, f"{axis}.encoder") * self.resolution
