"""One simulated unit's parameters: StageParams with some fields changed, named by their
dotted path ("friction.Fc", "motor.R", "firmware.fine_tune_threshold_counts").

    params = with_overrides(StageParams(), {"friction.Fc": 1.41, "motor.R": 11.3})

`plant-sim --params-json` takes such a mapping as JSON (a file, or the text itself).
"""

from __future__ import annotations

import dataclasses
import json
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
    return with_overrides(StageParams(), data)


__all__ = ["load_params_json", "tunable", "with_overrides"]
