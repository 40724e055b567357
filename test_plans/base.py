"""What every plan is built from: limits, measurements, the plugs it is handed, and
the few stage steps all plans share (move and wait, read the reference after a dwell).

A plan never reaches past its context: it talks to the stage through `ctx.client`
(drivers.StageClient, or what stands in for it: the commands of StageClientLike), reads the reference sensor through `ctx.reference`, and
writes what it measures through `ctx.record_target` / its returned measurements.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from drivers import AxisStatus, MoveResult, StageError
from drivers.protocol import TICK_S

from .report import PlanFigure, Section
from .scoring import TOLERANCE_UM

TS = TICK_S  # the stage clock's tick, s (from the protocol)
DWELL_S = 0.5  # the paper reads the steady state 500 ms after the move stops
# The kinds of stage a plan can run on: "dc", the paper's closed-loop DC stage (pid, smc, smc-ft;
# OPEN_LOOP, gains), and "stepper", driven open loop (controller "stepper": no OPEN_LOOP, no gains).
STAGES = ("dc", "stepper")


@dataclass(frozen=True)
class Limit:
    low: float | None = None
    high: float | None = None

    def holds(self, value: float) -> bool:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return False
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)

    def __str__(self) -> str:
        if self.low is not None and self.high is not None:
            return f"{self.low:g}..{self.high:g}"
        return f">= {self.low:g}" if self.low is not None else f"<= {self.high:g}"


SPEC, PAPER = "spec", "paper"  # a limit the stage must meet (+-2 um), or one the paper's stage met


@dataclass(frozen=True)
class Measurement:
    name: str
    value: float
    unit: str
    limit: Limit | None = None
    kind: str = SPEC

    @property
    def passed(self) -> bool:
        return self.limit is None or self.limit.holds(self.value)

    def as_dict(self) -> dict:
        out = {"name": self.name, "value": self.value, "unit": self.unit, "passed": self.passed, "kind": self.kind}
        if self.limit is not None:
            out["limit"] = str(self.limit)
        return out


class StageClientLike(Protocol):
    """The commands a plan gives the stage: drivers.StageClient's, with its meanings and errors
    (the rig hands plans a wrapper of one; a campaign, the simulator's direct client)."""

    def ping(self) -> int: ...
    def move(self, axis: str, target_m: float) -> int: ...
    def move_together(self, targets: dict[str, float], then_wait_s: float | None = None) -> dict[str, int]: ...
    def wait_done(self, axis: str, timeout_s: float = 30.0) -> MoveResult: ...
    def wait_together(self, axes, timeout_s: float = 30.0) -> dict[str, MoveResult]: ...
    def move_and_wait(self, axis: str, target_m: float, timeout_s: float = 30.0) -> MoveResult: ...
    def check_move(self, axis: str) -> None: ...
    def status(self, axis: str) -> AxisStatus: ...
    def stop(self, axis: str | None = None) -> None: ...
    def clear(self, axis: str) -> None: ...
    def open_loop(self, axis: str, volts: float, ticks: int) -> None: ...
    def set_telemetry_rate(self, divider_ticks: int) -> None: ...
    def set_controller(self, axis: str, name: str) -> None: ...
    def set_profile(self, axis: str, accel_m_s2: float, vmax_m_s: float) -> None: ...
    def set_smc_params(self, axis: str, p1: float, p2: float, mu: float, d: float) -> None: ...
    def set_pid_params(self, axis: str, kp: float, ki: float, kd: float) -> None: ...


class ReferenceSensor(Protocol):
    """Where the true position comes from (the paper's laser interferometer)."""

    def read(self, axis: str, at_tick: int) -> float:
        """Position in metres of `axis` at stage tick `at_tick` or the first sample after it."""


@dataclass
class PlanContext:
    """The plugs and settings one plan run (one controller) is given."""

    client: StageClientLike
    reference: ReferenceSensor
    controller: str
    seed: int
    options: dict
    record_target: Callable[[dict], None]  # one finished target -> results (written at once)
    advance: Callable[[int], None] = lambda n: None  # progress
    done: dict = field(default_factory=dict)  # (axis, index) already in the results (resume) -> its settle ticks
    kept_targets: dict = field(default_factory=dict)  # the same keys -> the row's target_mm, as results.csv has it
    # the telemetry frames between two ticks (columns "tick", "X.reference", ...); None: this run has none
    trace: Callable[[int, int], np.ndarray] | None = None
    # on resume: drive the finished targets again (a deterministic simulator, where only the replay
    # reproduces the stage's state exactly, and it is fast), or skip them (a real stage)
    replay: bool = True

    def telemetry(self, start_tick: int, end_tick: int) -> np.ndarray:
        """The telemetry frames from start_tick to end_tick, for a plan that reads the stage's trace."""
        if self.trace is None:
            raise StageError("this plan reads the stage's telemetry, and this run has none")
        return self.trace(start_tick, end_tick)

    def skips(self, index: int, axes) -> bool:
        """On resume without replay: whether target `index` is finished on every axis and skipped.
        Given {axis: target in m}, a kept row of another target raises KeptRowDiffers: results.csv
        then holds another plan's, seed's or options' rows, and a real stage cannot replay them to tell."""
        if self.replay or not all((axis, index) in self.done for axis in axes):
            return False
        if isinstance(axes, Mapping):
            for axis, target_m in axes.items():
                kept = self.kept_targets.get((axis, index))
                if kept is not None and round(float(target_m) * 1e3, 6) != round(float(kept), 6):
                    raise KeptRowDiffers(f"{axis} target {index} is {float(target_m) * 1e3:.6f} mm in this plan and "
                                         f"{float(kept):.6f} mm in results.csv")
        return True


class KeptRowDiffers(ValueError):
    """On resume: a finished target's row in results.csv is not of the target the plan has there."""


class Plan:
    """A plan: what to do for one controller, and how to score and report what it recorded.

    Subclass it, give `name`, `options` and the four steps (`total_steps`, `run`, `summarize`,
    `measurements`), and register the class under the `stagerig.plans` entry-point group; the
    hooks below it (the paper's figures, the report's sections and figures) default to none.
    """

    name: str = ""
    options: dict = {}  # name -> test_plans.options.Option: type, default, range and help
    stages: tuple[str, ...] = STAGES  # the kinds of stage it can run on (a run on another is refused before it starts)

    @property
    def defaults(self) -> dict:
        """Its options and their default values."""
        return {name: option.default for name, option in self.options.items()}

    @property
    def description(self) -> str:
        """One line for `rig plans`: the first line of the plan's docstring."""
        doc = (type(self).__doc__ or "").strip()
        return doc.splitlines()[0] if doc else ""

    def total_steps(self, options: dict) -> int:
        """Progress units of one controller's run."""
        raise NotImplementedError

    def run(self, ctx: PlanContext) -> dict:
        """Drive the stage; every scored target goes to ctx.record_target as it finishes.
        Returns what is not in the rows (e.g. stage time, trace figures): extras.json keeps it."""
        raise NotImplementedError

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        """One controller's summary from its rows (a pandas DataFrame) and run() output,
        scored with the run's options (its tolerance_um)."""
        raise NotImplementedError

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        """The measurements with limits that decide the controller's verdict."""
        raise NotImplementedError

    def target_of(self, options: dict, seed: int) -> dict[tuple[str, int], float] | None:
        """{(axis, index): target in m} of every target the plan sets with these options and seed, or
        None (not known before it runs): a run folder's rows of other targets are another run's."""
        return None

    # -- the paper's figures: what "paper reproduced" compares with (none by default)

    def paper_note(self, options: dict) -> str | None:
        """Why a run with these options is not compared with the paper's figures, or None."""
        return None

    def paper_measurements(self, controller: str, summary: dict, options: dict) -> list[Measurement]:
        """Comparisons (kind PAPER) of this controller's summary with the paper's stage."""
        return []

    # -- the report

    def extra_summary(self, controllers: dict) -> dict:
        """Keys the plan adds to summary.json from every finished controller's summary."""
        return {}

    def report_sections(self, summary: dict) -> list[Section]:
        """What the plan adds to report.md / report.html (after the verdicts, before the figures)."""
        return []

    def figures(self, rows, summary: dict, extras: dict) -> list[PlanFigure]:
        """The figures it draws from the run's rows, summary and extras.json."""
        return []


def stage_of(controller: str) -> str:
    """The kind of stage that has this controller (the stage's CONTROLLER accepts only its own)."""
    return "stepper" if controller == "stepper" else "dc"


def settings_note(options: dict) -> str | None:
    """For plans compared with the paper's Section IV runs: why these options are not those."""
    set_here = sorted({key.split(".")[0] for key in options if "." in key})
    if set_here:
        return f"this run sets its own {', '.join(set_here)} settings; the paper's tables are for its Section IV ones"
    if float(options.get("tolerance_um", TOLERANCE_UM)) != TOLERANCE_UM:
        return f"this run scores against +-{options.get('tolerance_um')} um; the paper's tables are for +-{TOLERANCE_UM:g} um"
    return None


def move_and_wait(ctx: PlanContext, targets: dict[str, float], timeout_s: float = 30.0) -> dict:
    """Start every axis toward its target, then wait for each to report done (each step one
    round trip for all the axes, not one per axis)."""
    ctx.client.move_together(targets, then_wait_s=timeout_s)
    return ctx.client.wait_together(list(targets), timeout_s)


def return_to(ctx: PlanContext, targets: dict[str, float]) -> None:
    """Resumed without replay: go to where the last finished target left the stage, and come to rest."""
    results = move_and_wait(ctx, targets)
    wait_until_quiet(ctx, results, max(r.tick for r in results.values()))


def reference_after_dwell(ctx: PlanContext, results: dict, dwell_s: float = DWELL_S) -> tuple[int, dict]:
    """Read the reference of each axis `dwell_s` of stage time after the last one stopped.
    Returns the stage ticks the step took (longest move + dwell) and the readings."""
    dwell = int(round(dwell_s / TS))
    at_tick = max(r.tick for r in results.values()) + dwell
    wait_until_quiet(ctx, results, at_tick)  # first: the telemetry it waits for holds the reading too
    reference = {axis: ctx.reference.read(axis, at_tick) for axis in results}
    return max(r.settle_ticks for r in results.values()) + dwell, reference


def wait_until_quiet(ctx: PlanContext, axes, from_tick: int, frames: int = 3, limit_s: float = 5.0) -> None:
    """Before the next command: wait (in stage time) until, for `frames` telemetry frames in a
    row, no axis' encoder or drive voltage has changed, so every move starts from rest.
    (The original PID can still be trimming 0.5 s after it reported done.)"""
    if ctx.trace is None:
        return
    span = frames * max(1, int(ctx.options.get("telemetry_divider", 1)))
    end, last = from_tick + span, from_tick + int(limit_s / TS)
    while end <= last:
        trace = ctx.trace(end - span, end)
        if len(trace["tick"]) >= frames and all(
                _constant(trace[f"{a}.encoder"]) and _constant(trace[f"{a}.voltage"]) for a in axes):
            return
        end += span


def _constant(values: np.ndarray) -> bool:
    """All the same (for the few frames of a quiet check a list is quicker than numpy's reductions)."""
    listed = values.tolist()
    return listed.count(listed[0]) == len(listed)


def target_row(ctx: PlanContext, plan: str, axis: str, index: int, target_m: float, result, reference_m: float) -> dict:
    """One row of results.* for a scored target. First makes sure the move still counts:
    a fault or emergency stop of the axis since it began (during the dwell, say), or
    another node answering for the stage, raises instead (StageError): no row, and a
    resumed run measures the target again."""
    ctx.client.check_move(axis)
    error_um = (reference_m - target_m) * 1e6
    return {
        "plan": plan, "controller": ctx.controller, "axis": axis, "index": index,
        "target_mm": target_m * 1e3, "encoder_mm": result.position_m * 1e3,
        "reference_mm": reference_m * 1e3, "error_um": error_um,
        "settle_time_s": result.settle_time_s, "fine_tune_loops": result.fine_tune_loops,
        # judged on error_um as results.csv holds it (to 1e-6 um), the number the verdict is scored from
        "pass": abs(round(error_um, 6)) <= ctx.options.get("tolerance_um", TOLERANCE_UM), "tick": result.tick,
    }
