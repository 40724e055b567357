"""One simulated unit's parameters: StageParams with some fields changed, named by their
dotted path ("friction.Fc", "motor.R", "firmware.fine_tune_threshold_counts").

    params = with_overrides(StageParams(), {"friction.Fc": 1.41, "motor.R": 11.3})

`plant-sim --params-json` takes such a mapping as JSON (a file, or the text itself).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from .params import StageParams


def tunable() -> dict[str, int | float]:
    """Every number that can vary per unit, with its default: {"motor.R": 11.0, ...}."""
    out = {}
    for group in dataclasses.fields(StageParams):
        value = getattr(StageParams(), group.name)
        if dataclasses.is_dataclass(value):
            for f in dataclasses.fields(value):
                default = getattr(value, f.name)
                if isinstance(default, (int, float)) and not isinstance(default, bool):
                    out[f"{group.name}.{f.name}"] = default
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[group.name] = value
    return out


# Every parameter is a finite number >= 0; these are divisors, sizes or rates the simulation needs
# > 0 (a J of 0 or a map step of 0 is no stage), and substeps counts at least 1.
POSITIVE = frozenset({
    "motor.R", "motor.Kt", "motor.J", "motor.r", "motor.u_max", "friction.vs", "friction.sigma0",
    "friction.waviness_correlation", "friction.roughness_correlation", "friction.washboard_correlation",
    "friction.patch_width", "friction.map_step", "encoder.resolution", "travel.hard_limit", "travel.soft_limit",
    "profile.accel", "profile.vmax", "smc.p1", "smc.p2", "smc.d", "firmware.move_timeout",
    "firmware.following_error_limit", "x.load", "y.load", "substeps", "stiff_substeps"})
PLAUSIBLE = 1e6  # within this factor of the stage's value (1e-300 ohm or 1e30 counts make no stage: NaN, overflow)


def value_problem(name: str, value: float) -> str:
    """Why a stage cannot take this value of a parameter ("" when it can)."""
    known = tunable()
    if name not in known:
        return f"no stage parameter {name!r}; parameters: {', '.join(sorted(known))}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"{name} must be a finite number"
    if isinstance(known[name], int):
        value = round(value)  # as the stage gets it
    if name == "substeps":
        return "" if value >= 1 else "substeps must be >= 1"
    if name in POSITIVE and not value > 0:
        return f"{name} must be > 0"
    if value < 0:
        return f"{name} must be >= 0"
    nominal = float(known[name])
    if nominal > 0 and not nominal / PLAUSIBLE <= value <= nominal * PLAUSIBLE and value != 0:
        return f"{name} {value:g} is more than {PLAUSIBLE:g} times off the stage's {nominal:g}: no stage"
    return ""


def with_overrides(params: StageParams, overrides: dict[str, float]) -> StageParams:
    """`params` with each named field set (ints stay ints); ValueError names an unknown field."""
    known = tunable()
    groups: dict[str, dict] = {}
    top: dict = {}
    for name, value in overrides.items():
        if name not in known:
            raise ValueError(f"no stage parameter {name!r}; parameters: {', '.join(sorted(known))}")
        value = int(round(value)) if isinstance(known[name], int) else float(value)
        group, _, field = name.partition(".")
        if field:
            groups.setdefault(group, {})[field] = value
        else:
            top[group] = value
    changed = {g: dataclasses.replace(getattr(params, g), **fields) for g, fields in groups.items()}
    return dataclasses.replace(params, **changed, **top)


def load_params_json(given: str | Path) -> StageParams:
    """StageParams with the overrides of a JSON object ({"friction.Fc": 1.41, ...}), given
    as the text itself (it starts with "{") or as the path of a file holding it."""
    text = str(given)
    try:
        data = json.loads(text if text.lstrip().startswith("{") else Path(text).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"stage parameters {text}: {err}") from None
    if not isinstance(data, dict) or not all(isinstance(v, (int, float)) for v in data.values()):
        raise ValueError(f"stage parameters {text}: expected an object of numbers, e.g. {{\"friction.Fc\": 1.41}}")
    for name, value in data.items():
        if why := value_problem(name, value):
            raise ValueError(f"stage parameters {text}: {why}")
    return with_overrides(StageParams(), data)


__all__ = ["POSITIVE", "load_params_json", "tunable", "value_problem", "with_overrides"]
