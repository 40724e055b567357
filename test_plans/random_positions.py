"""random: random X targets in +-38 mm, steady state 500 ms after the move stops, scored like Table III."""

from __future__ import annotations

from .base import Limit, Measurement, PlanContext, move_and_wait, reference_after_dwell, target_row
from .options import TRAVEL_MM, Option, tolerance
from .scoring import error_stats, failures
from .targets import random_targets


class RandomPositions:
    name = "random"
    options = {"count": Option(1000, int, 1, 100_000), "span_mm": Option(38.0, float, 0.001, TRAVEL_MM),
               "tolerance_um": tolerance()}
    defaults = {name: option.default for name, option in options.items()}

    def targets(self, options: dict, seed: int):
        return random_targets(int(options["count"]), seed=seed, span=float(options["span_mm"]) * 1e-3)

    def total_steps(self, options: dict) -> int:
        return int(options["count"])

    def run(self, ctx: PlanContext) -> dict:
        stage_ticks = 0
        for index, target in enumerate(self.targets(ctx.options, ctx.seed)):
            results = move_and_wait(ctx, {"X": float(target)})
            ticks, reference = reference_after_dwell(ctx, results)
            stage_ticks += ticks
            if ("X", index) not in ctx.done:
                ctx.record_target(target_row(ctx, self.name, "X", index, float(target), results["X"], reference["X"]))
            ctx.advance(1)
        return {"stage_ticks": stage_ticks}

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        tol = float(options["tolerance_um"])
        return {"X": error_stats(rows["error_um"], tol) | {"failures": failures(rows["target_mm"] / 1e3, rows["error_um"], tol)}}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        s = summary["X"]
        return [Measurement("X targets scored", s["n"], "", Limit(int(options["count"]), int(options["count"]))),
                Measurement("X failures", len(s["failures"]), "", Limit(0, 0))]
