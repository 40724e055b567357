"""Plan options: each has a type, a default and a documented range, so a bad value is one
clear error before the stage moves, never a run that measures nothing or runs away."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

from drivers import SOFT_LIMIT_M
from drivers.protocol import PID_PARAMS, PROFILE_ACCEL_RANGE, PROFILE_VMAX_RANGE, SMC_PARAMS

from .base import StageClientLike
from .scoring import TOLERANCE_UM

TRAVEL_MM = SOFT_LIMIT_M * 1e3
_INTEGER = re.compile(r"[+-]?\d+", re.ASCII)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", re.ASCII)  # as written in a lab: no 1_0, no inf


class OptionError(ValueError):
    """An option the rig cannot use: unknown, of the wrong type or outside its range."""


@dataclass(frozen=True)
class Option:
    default: object
    kind: type = float  # int, float or str
    low: float | None = None
    high: float | None = None
    check: Callable[[str], str | None] | None = None  # str options: returns why the value is bad, or None
    help: str = ""
    above_low: bool = False  # the value must be more than `low`, not `low` itself (a gain the firmware wants > 0)

    def summary_line(self) -> str:
        """What `rig plans` says of it: the help, the default and the range."""
        facts = [f"default {self.default}"] if self.default is not None else []
        if self.kind is not str:
            facts.append(self.describe())
        return f"{self.help} ({'; '.join(facts)})" if self.help else "; ".join(facts)

    def describe(self) -> str:
        if self.kind is str:
            return self.help or "text"
        word = "an integer" if self.kind is int else "a number"
        if self.above_low:
            return f"{word} above {self.low:g}, up to {self.high:g}"
        return f"{word} in {self.low:g}..{self.high:g}"

    def parse(self, name: str, value):
        """`value` as given on the command line (text) or in a file (int, float, str)."""
        bad = OptionError(f"option {name} must be {self.describe()}, not {value!r}")
        if isinstance(value, bool):
            raise bad
        if self.kind is str:
            value = str(value)
            if self.check and (why := self.check(value)):
                raise OptionError(f"option {name}: {why}")
            return value
        if self.kind is int:
            if isinstance(value, str) and _INTEGER.fullmatch(value.strip()):
                value = int(value)
            if not isinstance(value, int):
                raise bad
        else:
            if isinstance(value, str) and not _NUMBER.fullmatch(value.strip()):
                raise bad
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise bad from None
            if not math.isfinite(value):
                raise bad
        if not self.low <= value <= self.high or (self.above_low and value == self.low):
            raise bad
        return value


# Options every plan takes. The controller gains and the motion profile are sent to both axes
# before the plan starts; left out, the stage keeps its own. Their ranges are what the firmware
# accepts (docs/protocol.md, drivers.protocol.vocabulary): a value it would refuse is refused here,
# before anything starts.
COMMON = {
    "telemetry_divider": Option(490, int, 1, 65535, help="a telemetry frame every N ticks (490: 20 Hz of stage time); "
                                                         "plans raise the rate where they need to"),
    "landing_trace": Option(1, int, 0, 1_000_000, help="a telemetry frame every tick while a landing settles, from "
                                                       "the end of its profile to MOVE_DONE: 1 every landing, N the "
                                                       "first and every Nth after it, 0 none (rig/landing_trace.py)"),
    "telemetry_file": Option(0, int, 0, 1, help="1: every telemetry frame also to telemetry-<controller>.parquet"),
}
GAINS = {
    **{f"smc.{p}": Option(None, float, 0.0, 1e9, above_low=True,
                          help="SMC gain, sent to both axes (the smc group goes together)")
       for p in SMC_PARAMS},
    **{f"pid.{p}": Option(None, float, 0.0, 1e9, above_low=p == "ki",
                          help="PID gain, sent to both axes (the pid group goes together)")
       for p in PID_PARAMS},
    "profile.accel": Option(None, float, *PROFILE_ACCEL_RANGE,
                            help="m/s^2, what the firmware's PROFILE accepts (with profile.vmax)"),
    "profile.vmax": Option(None, float, *PROFILE_VMAX_RANGE, help="m/s (with profile.accel)"),
}
GAIN_GROUPS = {"smc": SMC_PARAMS, "pid": PID_PARAMS, "profile": ("accel", "vmax")}


def tolerance() -> Option:
    """The +- band a target must land in; one value for the rows, the statistics and the verdict."""
    return Option(TOLERANCE_UM, float, 0.001, 1000.0, help="um: the +- band a target must land in "
                                                          "(rows, statistics and verdict)")


def parse_options(plan_name: str, own: dict[str, Option], given: dict) -> dict:
    """The plan's options: defaults, overridden by `given` (text or typed values), each checked."""
    known = own | COMMON | GAINS
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise OptionError(f"plan {plan_name} has no option {', '.join(unknown)}; it takes "
                          f"{', '.join(sorted(own | COMMON))} and the gains {', '.join(GAINS)}")
    out = {name: option.default for name, option in (own | COMMON).items()}
    out |= {name: known[name].parse(name, value) for name, value in given.items()}
    for group, params in GAIN_GROUPS.items():
        keys = [f"{group}.{p}" for p in params]
        present = [k for k in keys if k in given]
        if present and len(present) != len(keys):
            raise OptionError(f"the {group} settings go together: give {', '.join(keys)}")
    return out


def gains(options: dict) -> dict[str, dict[str, float]]:
    """{"smc": {"p1": ..}, "pid": {..}, "profile": {"accel": .., "vmax": ..}}: only the groups given."""
    return {group: {p: options[f"{group}.{p}"] for p in params}
            for group, params in GAIN_GROUPS.items() if f"{group}.{params[0]}" in options}


def send_settings(client: StageClientLike, axes, controller: str, options: dict) -> None:
    """Before a plan: the controller on every axis, then the gain groups and profile the options give."""
    settings = gains(options)
    for axis in axes:
        client.set_controller(axis, controller)
        if "smc" in settings:
            client.set_smc_params(axis, **settings["smc"])
        if "pid" in settings:
            client.set_pid_params(axis, **settings["pid"])
        if "profile" in settings:
            client.set_profile(axis, settings["profile"]["accel"], settings["profile"]["vmax"])
