"""The paper's tests, automated: each plan moves the stage through the drivers only and
scores what it measures against its limits. What a plan is made of (and what a plan of
your own, registered under the `stagerig.plans` entry points, imports) is here."""

from .base import (DWELL_S, PAPER, SPEC, STAGES, TS, KeptRowDiffers, Limit, Measurement, Plan, PlanContext, StageClientLike, move_and_wait,
                   reference_after_dwell, return_to, settings_note, stage_of, target_row)
from .options import Option, OptionError, tolerance
from .registry import PlanError, call_hook, checked_measurements, find_plan, installed_plans, plan_names
from .report import PlanFigure, Section, Table, label
from .scoring import TOLERANCE_UM, error_stats, failures

__all__ = ["DWELL_S", "PAPER", "SPEC", "STAGES", "TOLERANCE_UM", "TS", "KeptRowDiffers", "Limit", "Measurement", "Option", "OptionError", "Plan",
           "PlanContext", "PlanError", "PlanFigure", "Section", "StageClientLike", "Table", "call_hook", "checked_measurements", "error_stats", "failures", "find_plan",
           "installed_plans", "label", "move_and_wait", "plan_names", "reference_after_dwell", "return_to",
           "settings_note", "stage_of", "target_row", "tolerance"]
