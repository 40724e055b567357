"""The two verdicts of a run: does the stage meet the spec (+-2 um), and does it reproduce
what the paper's stage did (Lim & Yang).

A plan's own measurements are spec limits (or, for a plan that identifies the plant, the
paper's). Its paper measurements compare a controller with the paper's stage; they apply
only when the plan says the run used the paper's settings (its paper_note is None)."""

from __future__ import annotations

from test_plans import PAPER, SPEC, Measurement, Plan, checked_measurements


def measurements_of(plan: Plan, controller: str, summary: dict, options: dict) -> list[Measurement]:
    """Everything one controller is judged on: the plan's limits, then the paper's where they apply
    (each a Measurement of a number, else PlanError: no verdict is made from anything else)."""
    found = checked_measurements(plan, plan.measurements(summary, options))
    if plan.paper_note(options) is None:
        found = found + checked_measurements(plan, plan.paper_measurements(controller, summary, options))
    return found


def spec_verdict(measurements: list[Measurement]) -> str:
    """pass/fail on the spec limits; a plan with none (impulse) is judged on the paper's;
    one that scored nothing against a limit has not passed."""
    judged = [m for m in measurements if m.kind == SPEC and m.limit is not None] or \
             [m for m in measurements if m.limit is not None]
    return "pass" if judged and all(m.passed for m in judged) else "fail"


def paper_verdict(measurements: list[Measurement]) -> str:
    """reproduced / not reproduced / not compared (no paper figure applies to this run)."""
    paper = [m for m in measurements if m.kind == PAPER]
    if not paper:
        return "not compared"
    return "reproduced" if all(m.passed for m in paper) else "not reproduced"


def overall_paper_verdict(per_controller: dict[str, str]) -> str:
    compared = [v for v in per_controller.values() if v != "not compared"]
    if not compared:
        return "not compared"
    return "reproduced" if all(v == "reproduced" for v in compared) else "not reproduced"
