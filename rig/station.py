"""Station configuration: where the stage is. The same plan runs against the simulated
stage or a real one; only this differs.

    # station.toml (see docs/station.example.toml)
    plant_sim = false           # true for a plant-sim started by hand: the rig holds its clock
    [can]
    interface = "pcan"          # any python-can interface; omit to use python-can's own config
    channel = "PCAN_USBBUS1"
    bitrate = 1000000
    [telemetry]
    port = "/dev/ttyUSB0"       # the stage's UART debug port
    baudrate = 3000000
    [reference]
    source = "telemetry"        # the reference position in the telemetry frames, or "encoder"
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path


class StationError(ValueError):
    pass


@dataclass(frozen=True)
class Station:
    name: str = "simulated"
    simulated: bool = True
    can: dict = field(default_factory=dict)  # passed to can.Bus(**can)
    telemetry_port: str | None = None
    telemetry_baudrate: int = 3_000_000
    reference: str = "telemetry"
    simulator_args: tuple[str, ...] = ()  # extra plant-sim options (e.g. --drop-rate 0.01)
    plant_sim: bool = False  # the stage on this station's bus is a plant-sim: lockstep and reset per run

    @classmethod
    def load(cls, path: str | Path) -> "Station":
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise StationError(f"station file {path} does not exist") from None
        except tomllib.TOMLDecodeError as err:
            raise StationError(f"station file {path}: {err}") from None
        can_section = dict(data.get("can", {}))
        telemetry = data.get("telemetry", {})
        reference = data.get("reference", {}).get("source", "telemetry")
        if reference not in ("telemetry", "encoder"):
            raise StationError(f"station file {path}: [reference] source must be 'telemetry' or 'encoder', not {reference!r}")
        if reference == "telemetry" and not telemetry.get("port"):
            raise StationError(f"station file {path}: [telemetry] port is needed for the reference sensor")
        return cls(name=data.get("name", path.stem), simulated=False, can=can_section,
                   telemetry_port=telemetry.get("port"), telemetry_baudrate=int(telemetry.get("baudrate", 3_000_000)),
                   reference=reference, plant_sim=bool(data.get("plant_sim", False)))

    def describe(self) -> dict:
        return {"name": self.name, "simulated": self.simulated, "can": self.can,
                "telemetry_port": self.telemetry_port, "reference": self.reference,
                "plant_sim": self.plant_sim}
