"""fig11: the step sweep of Fig. 11, X and Y together, scored like Table II."""

from __future__ import annotations

from .base import DWELL_S, TS, Limit, Measurement, PlanContext, move_and_wait, reference_after_dwell, return_to, target_row
from .options import Option, tolerance
from .scoring import error_stats, failures
from .targets import fig11_targets

AXES = ("X", "Y")


class StepSweep:
    name = "fig11"
    options = {"max_multiple": Option(250, int, 1, 250), "tolerance_um": tolerance()}  # k > 250: no step fits in 20 mm
    defaults = {name: option.default for name, option in options.items()}

    def targets(self, options: dict):
        return fig11_targets(int(options["max_multiple"]))

    def total_steps(self, options: dict) -> int:
        return len(self.targets(options))

    def run(self, ctx: PlanContext) -> dict:
        ctx.client.move_and_wait("X", 0.0)  # Step 1: zero, then sweep from there
        ctx.client.move_and_wait("Y", 0.0)
        stage_ticks = 0
        targets = self.targets(ctx.options)
        for index, target in enumerate(targets):
            if ctx.skips(index, AXES):
                stage_ticks += max(ctx.done[(axis, index)] for axis in AXES) + int(round(DWELL_S / TS))
                ctx.advance(1)
                continue
            if index and ctx.skips(index - 1, AXES):  # resumed: from where the last finished target left it
                return_to(ctx, {axis: float(targets[index - 1]) for axis in AXES})
            results = move_and_wait(ctx, {axis: float(target) for axis in AXES})
            ticks, reference = reference_after_dwell(ctx, results)
            stage_ticks += ticks
            for axis in AXES:
                if (axis, index) not in ctx.done:  # on resume, replayed but already recorded
                    ctx.record_target(target_row(ctx, self.name, axis, index, float(target), results[axis], reference[axis]))
            ctx.advance(1)
        return {"stage_ticks": stage_ticks}

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        tol, out = float(options["tolerance_um"]), {}
        for axis in AXES:
            mine = rows[rows["axis"] == axis]
            out[axis] = error_stats(mine["error_um"], tol) | {"failures": failures(mine["target_mm"] / 1e3, mine["error_um"], tol)}
        return out

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        n = self.total_steps(options)
        out = []
        for axis in AXES:
            s = summary[axis]
            out.append(Measurement(f"{axis} targets scored", s["n"], "", Limit(n, n)))
            out.append(Measurement(f"{axis} within +-{options['tolerance_um']:g} um", s["pct_within_2um"], "%", Limit(100.0, 100.0)))
        return out
