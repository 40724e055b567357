"""What a plan adds to the run's report: sections of paragraphs and tables (report.md and
report.html) and figures with their captions (matplotlib, drawn without a display).
The rig lays them out; a plan only says what they hold."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

CONTROLLER_LABEL = {"pid": "PID (original)", "smc": "SMC", "smc-ft": "SMC + fine tuning", "stepper": "stepper (open loop)"}


def label(controller: str) -> str:
    """The controller as the report names it."""
    return CONTROLLER_LABEL.get(controller, controller)


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]


@dataclass
class Section:
    """A heading and what follows it: paragraphs (str), bullet lists (list of str) and Tables."""

    heading: str
    blocks: list = field(default_factory=list)


@dataclass
class PlanFigure:
    """One figure of the report: saved as DIR/figures/NAME.png, shown with its caption."""

    name: str
    caption: str
    figure: Any  # a matplotlib.figure.Figure
