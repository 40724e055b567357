"""random: random X targets in +-38 mm, steady state 500 ms after the move stops, scored like Table III."""

from __future__ import annotations

from .base import DWELL_S, TS, Limit, Measurement, PlanContext, move_and_wait, reference_after_dwell, return_to, target_row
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
        targets = self.targets(ctx.options, ctx.seed)
        for index, target in enumerate(targets):
            if ctx.skips(index, ("X",)):
                stage_ticks += max(ctx.done[(axis, index)] for axis in ("X",)) + int(round(DWELL_S / TS))
                ctx.advance(1)
                continue
            if index and ctx.skips(index - 1, ("X",)):  # resumed: from where the last finished target left it
                return_to(ctx, {"X": float(targets[index - 1])})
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
