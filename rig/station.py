"""Station configuration: where the stage is. The same plan runs against the simulated
stage or a real one; only this differs.

    # station.toml (see docs/station.example.toml)
    name = "bench-2"
    plant_sim = false           # true for a plant-sim started by hand: the rig holds its clock
    [can]
    interface = "pcan"          # any python-can interface; omit the section to use python-can's own config
    channel = "PCAN_USBBUS1"
    bitrate = 1000000
    [can.options]               # anything else can.Bus(...) of that interface takes
    [telemetry]
    port = "/dev/ttyUSB0"       # the stage's UART debug port
    baudrate = 3000000
    [reference]
    source = "telemetry"        # the reference position in the telemetry frames, or "encoder"
    [stage]
    soft_limit_mm = 39.5        # targets beyond +-this (from SET_ZERO) are refused before sending
    [controller]                # optional: gains and profile sent before every plan (see README)
    smc = { p1 = 1.0, p2 = 1.0, mu = 1.0, d = 1.0 }

    # or a stage the rig simulates itself (docs/station.stepper.toml): no [can], [telemetry], plant_sim
    [simulator]
    stage = "stepper"           # plant-sim --stage: "dc" (the paper's DC stage) or "stepper"

Every key is checked against the schema below: a wrong type or an unknown key is an error
naming it, never silently ignored.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import can

from test_plans.options import GAIN_GROUPS, GAINS, OptionError

from .errors import StationError


# section -> key -> the types its value may have
SCHEMA: dict[str, dict[str, tuple[type, ...]]] = {
    "": {"name": (str,), "plant_sim": (bool,)},
    "can": {"interface": (str,), "channel": (str, int), "bitrate": (int,), "data_bitrate": (int,), "fd": (bool,),
            "options": (dict,)},
    "telemetry": {"port": (str,), "baudrate": (int,)},
    "reference": {"source": (str,)},
    "stage": {"soft_limit_mm": (float, int)},
    "controller": {group: (dict,) for group in GAIN_GROUPS},
    "simulator": {"stage": (str,)},
}
SIMULATED_STAGES = {"dc": "smc-ft", "stepper": "stepper"}  # plant-sim --stage -> the controller a run uses by default
STAGE_CONTROLLERS = {"dc": ("pid", "smc", "smc-ft"), "stepper": ("stepper",)}
TYPE_NAMES = {str: "text", int: "an integer", bool: "true or false", dict: "a table", float: "a number"}


def read_toml(path: Path, what: str, error: type[Exception]) -> dict:
    """A TOML file's contents, or `error` with one line saying what is wrong with it."""
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{what} {path} cannot be read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise error(f"{what} {path}: {err}") from None


@dataclass(frozen=True)
class Station:
    name: str = "simulated"
    simulated: bool = True
    can: dict = field(default_factory=dict)  # passed to can.Bus(**can)
    telemetry_port: str | None = None
    telemetry_baudrate: int = 3_000_000
    reference: str = "telemetry"
    simulator_args: tuple[str, ...] = ()  # extra plant-sim options (e.g. --drop-rate 0.01)
    controller: dict = field(default_factory=dict)  # {"smc.mu": 1.1, ...}: plan options the station sets
    plant_sim: bool = False  # the stage on this station's bus is a plant-sim: lockstep and reset per run
    # targets beyond +-this (SET_ZERO coordinates) are refused before sending; None: the simulated
    # stage's own (its endpoints line), else the drivers' default (the paper's stage, SOFT_LIMIT_M)
    soft_limit_mm: float | None = None

    @classmethod
    def load(cls, path: str | Path) -> Station:
        path = Path(path)
        data = read_toml(path, "station file", StationError)
        _check_schema(path, data)
        if "simulator" in data:
            return cls._simulated(path, data)
        can_section = dict(data.get("can", {}))
        can_section |= can_section.pop("options", {})
        interface = can_section.get("interface")
        if interface is not None and interface not in can.VALID_INTERFACES:
            raise StationError(f"station file {path}: [can] interface {interface!r} is not a python-can interface "
                               f"({', '.join(sorted(can.VALID_INTERFACES))})")
        for key in ("bitrate", "data_bitrate"):
            if key in can_section and not 1 <= can_section[key] <= 10_000_000:
                raise StationError(f"station file {path}: [can] {key} must be 1..10000000 bit/s, not {can_section[key]}")
        telemetry = data.get("telemetry", {})
        baudrate = telemetry.get("baudrate", 3_000_000)
        if not 1 <= baudrate <= 100_000_000:
            raise StationError(f"station file {path}: [telemetry] baudrate must be 1..100000000, not {baudrate}")
        reference = data.get("reference", {}).get("source", "telemetry")
        if reference not in ("telemetry", "encoder"):
            raise StationError(f"station file {path}: [reference] source must be 'telemetry' or 'encoder', not {reference!r}")
        if reference == "telemetry" and not telemetry.get("port"):
            raise StationError(f"station file {path}: [telemetry] port is needed for the reference sensor")
        soft_limit = data.get("stage", {}).get("soft_limit_mm")
        if soft_limit is not None and not 0 < soft_limit < 10_000:  # NaN too
            raise StationError(f"station file {path}: [stage] soft_limit_mm must be more than 0 mm, not {soft_limit}")
        return cls(name=data.get("name", path.stem), simulated=False, can=can_section,
                   telemetry_port=telemetry.get("port"), telemetry_baudrate=baudrate,
                   reference=reference, controller=_controller(path, data.get("controller", {})),
                   plant_sim=data.get("plant_sim", False),
                   soft_limit_mm=float(soft_limit) if soft_limit is not None else None)

    @classmethod
    def _simulated(cls, path: Path, data: dict) -> Station:
        """A station whose stage the rig starts itself (plant-sim --stage ...)."""
        own = ("can", "telemetry", "plant_sim", "reference", "stage")  # a real stage's, or the simulator's own
        clash = [f"[{key}]" if isinstance(data[key], dict) else key for key in own if key in data]
        if clash:
            raise StationError(f"station file {path}: a [simulator] station is started by the rig, so it takes no "
                               f"{', '.join(clash)}")
        stage = data["simulator"].get("stage", "dc")
        if stage not in SIMULATED_STAGES:
            raise StationError(f"station file {path}: [simulator] stage must be one of {', '.join(SIMULATED_STAGES)}, "
                               f"not {stage!r}")
        return cls(name=data.get("name", path.stem), simulator_args=("--stage", stage),
                   controller=_controller(path, data.get("controller", {})))

    @property
    def simulated_stage(self) -> str | None:
        """Which stage the rig's plant-sim simulates ("dc", "stepper"); None for a stage the rig does not start."""
        if not self.simulated:
            return None
        stage, args = "dc", list(self.simulator_args)
        for i, arg in enumerate(args):
            if arg == "--stage" and i + 1 < len(args):
                stage = args[i + 1]
            elif arg.startswith("--stage="):
                stage = arg.split("=", 1)[1]
        return stage

    @property
    def default_controller(self) -> str:
        """The controller a run uses when none is named: the one of the stage the rig simulates, else smc-ft."""
        return SIMULATED_STAGES.get(self.simulated_stage or "dc", "smc-ft")

    def check_controllers(self, controllers) -> None:
        """StationError when the rig's own simulated stage has no such controller (the stepper stage runs
        open loop: 'stepper' only; the DC stage has no 'stepper'). A stage the rig does not start answers
        for itself (a NACK)."""
        stage = self.simulated_stage
        if stage is None:
            return
        if stage not in STAGE_CONTROLLERS:
            raise StationError(f"plant-sim has no stage {stage!r} (--stage takes {', '.join(STAGE_CONTROLLERS)})")
        wrong = [c for c in controllers if c not in STAGE_CONTROLLERS[stage]]
        if wrong:
            raise StationError(f"the simulated {stage} stage has no controller {', '.join(wrong)}: it takes "
                               f"{', '.join(STAGE_CONTROLLERS[stage])}")

    def check_settings(self, groups) -> None:
        """StationError when the rig's own simulated stepper stage is sent gains it has not got
        (`groups`: "smc", "pid", "profile" of the run's settings): it takes a profile only."""
        extra = sorted(set(groups) - {"profile"})
        if self.simulated_stage == "stepper" and extra:
            raise StationError(f"the simulated stepper stage runs open loop: it has no {' or '.join(extra)} gains "
                               f"(only profile.accel and profile.vmax apply)")

    def describe(self) -> dict:
        limit = {"soft_limit_mm": self.soft_limit_mm} if self.soft_limit_mm is not None else {}
        return {"name": self.name, "simulated": self.simulated, "can": self.can,
                "telemetry_port": self.telemetry_port, "reference": self.reference, "controller": self.controller,
                "plant_sim": self.plant_sim} | limit


def _check_schema(path: Path, data: dict) -> None:
    for key, value in data.items():
        if key in SCHEMA and key and not isinstance(value, dict):
            raise StationError(f"station file {path}: {key} must be a table ([{key}]), not {value!r}")
        section = key if isinstance(value, dict) else ""
        where = f"[{key}]" if section else key
        if section not in SCHEMA or (not section and key not in SCHEMA[""]):
            known = ", ".join(list(SCHEMA[""]) + [f"[{s}]" for s in SCHEMA if s])
            raise StationError(f"station file {path}: unknown key {where} (it takes {known})")
        for name, item in (value.items() if section else [(key, value)]):
            allowed = SCHEMA[section].get(name)
            label = f"[{section}] {name}" if section else name
            if allowed is None:
                raise StationError(f"station file {path}: unknown key {label} (it takes {', '.join(SCHEMA[section])})")
            if not isinstance(item, allowed) or (bool not in allowed and isinstance(item, bool)):
                raise StationError(f"station file {path}: {label} must be {' or '.join(TYPE_NAMES[t] for t in allowed)}, "
                                   f"not {item!r}")


def _controller(path: Path, section: dict) -> dict:
    """[controller] smc = {p1 = .., ..} -> {"smc.p1": .., ..}, each value checked like `-o smc.p1=..`."""
    out = {}
    for group, values in section.items():
        for param, value in values.items():
            name = f"{group}.{param}"
            if name not in GAINS:
                raise StationError(f"station file {path}: unknown key [controller] {name} "
                                   f"(the {group} table takes {', '.join(GAIN_GROUPS[group])})")
            try:
                out[name] = GAINS[name].parse(name, value)
            except OptionError as err:
                raise StationError(f"station file {path}: [controller] {err}") from None
        missing = [p for p in GAIN_GROUPS[group] if f"{group}.{p}" not in out]
        if missing:
            raise StationError(f"station file {path}: [controller] {group} needs {', '.join(GAIN_GROUPS[group])} "
                               f"(missing {', '.join(missing)})")
    return out
