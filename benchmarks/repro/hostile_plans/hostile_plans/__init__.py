"""Plans that misbehave (the hostile lab's plugin attacks, benchmarks/faults.py): each lands one
X target like the example plan and then does one thing wrong."""

from __future__ import annotations

import math
import sys
import time

from test_plans import (Limit, Measurement, Option, Plan, PlanContext, error_stats, move_and_wait,
                        reference_after_dwell, target_row, tolerance)


class _OneTarget(Plan):
    options = {"count": Option(2, int, 1, 100, help="landings"), "tolerance_um": tolerance()}

    def total_steps(self, options: dict) -> int:
        return int(options["count"])

    def run(self, ctx: PlanContext) -> dict:
        for index in range(int(ctx.options["count"])):
            target = (1.0 + index) * 1e-3
            results = move_and_wait(ctx, {"X": target})
            _, reference = reference_after_dwell(ctx, results)
            if ("X", index) not in ctx.done:
                ctx.record_target(target_row(ctx, self.name, "X", index, target, results["X"], reference["X"]))
            ctx.advance(1)
        return {}

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        return {"X": error_stats(rows["error_um"], float(options["tolerance_um"]))}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        n = int(options["count"])
        return [Measurement("landings scored", summary["X"]["n"], "", Limit(n, n)),
                Measurement("within tolerance", summary["X"]["pct_within_tol"], "%", Limit(100.0, 100.0))]


class Raises(_OneTarget):
    name = "hostile-raises"

    def run(self, ctx: PlanContext) -> dict:
        super().run(ctx)
        raise ZeroDivisionError("the plan's own bug")


class NanMeasurement(_OneTarget):
    name = "hostile-nan"

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        return [Measurement("spread", math.nan, "um", Limit(0.0, 2.0))]


class GarbageMeasurement(_OneTarget):
    name = "hostile-garbage"

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        return [Measurement("spread", "twelve", "um", Limit(0.0, 2.0)), None]  # type: ignore[list-item]


class NoMeasurements(_OneTarget):
    name = "hostile-no-limits"

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        return []


class NeverEnds(_OneTarget):
    name = "hostile-never-ends"

    def run(self, ctx: PlanContext) -> dict:
        super().run(ctx)
        while True:  # a plan stuck in its own loop, never asking the stage for anything
            time.sleep(0.1)


class BadRow(_OneTarget):
    name = "hostile-bad-row"

    def run(self, ctx: PlanContext) -> dict:
        results = move_and_wait(ctx, {"X": 1e-3})
        _, reference = reference_after_dwell(ctx, results)
        row = target_row(ctx, self.name, "X", 0, 1e-3, results["X"], reference["X"])
        row = dict(row) if isinstance(row, dict) else row
        try:
            row["reference_mm"] = row["target_mm"]  # claims a perfect landing the reference never saw
            row["error_um"] = 0.0
        except TypeError:
            pass
        ctx.record_target(row)
        results = move_and_wait(ctx, {"X": 2e-3})
        ctx.record_target({"axis": "Q", "index": -1, "error_um": float("nan")})
        return {}


class SummarizeRaises(_OneTarget):
    name = "hostile-summarize-raises"

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        raise KeyError("no such column")


class Misnamed(_OneTarget):
    name = "not-the-entry-point-name"


class BadOption(_OneTarget):
    name = "hostile-bad-option"
    options = {"count": Option(500, int, 1, 100, help="default outside its own range"), "tolerance_um": tolerance()}


class ClashOption(_OneTarget):
    name = "hostile-clash-option"
    options = {"count": Option(2, int, 1, 100, help="landings"), "tolerance_um": tolerance(),
               "telemetry_divider": Option("fast", str, help="a common option's name, another type")}


class SysExit(_OneTarget):
    name = "hostile-exit"

    def run(self, ctx: PlanContext) -> dict:
        super().run(ctx)
        sys.exit(0)  # a plan that ends the process with "success"
