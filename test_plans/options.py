"""Plan options: each has a type, a default and a documented range, so a bad value is one
clear error before the stage moves, never a run that measures nothing or runs away."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

from drivers import SOFT_LIMIT_M
from drivers.protocol import PID_PARAMS, SMC_PARAMS

TRAVEL_MM = SOFT_LIMIT_M * 1e3
_INTEGER = re.compile(r"[+-]?\d+")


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

    def describe(self) -> str:
        if self.kind is str:
            return self.help or "text"
        word = "an integer" if self.kind is int else "a number"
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
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise bad from None
            if not math.isfinite(value):
                raise bad
        if not self.low <= value <= self.high:
            raise bad
        return value


# Options every plan takes. The controller gains and the motion profile are sent to both axes
# before the plan starts; left out, the stage keeps its own.
COMMON = {
    # 20 Hz of stage time while a plan runs; plans raise the rate where they need to
    "telemetry_divider": Option(490, int, 1, 65535),
    # a telemetry frame every tick while a landing settles: 1 every landing, N the first and every Nth
    # after it, 0 none (rig/landing_trace.py)
    "landing_trace": Option(1, int, 0, 1_000_000),
    "telemetry_file": Option(0, int, 0, 1),  # 1: every frame also to telemetry-<controller>.parquet
}
GAINS = {
    **{f"smc.{p}": Option(None, float, -1e9, 1e9) for p in SMC_PARAMS},
    **{f"pid.{p}": Option(None, float, -1e9, 1e9) for p in PID_PARAMS},
    "profile.accel": Option(None, float, 0.001, 6.5535),  # m/s^2, the PROFILE frame's range
    "profile.vmax": Option(None, float, 1e-6, 0.16777215),  # m/s
}
GAIN_GROUPS = {"smc": SMC_PARAMS, "pid": PID_PARAMS, "profile": ("accel", "vmax")}


def tolerance() -> Option:
    """The +- band a target must land in; one value for the rows, the statistics and the verdict."""
    return Option(2.0, float, 0.001, 1000.0)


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
