"""repeatability: land on one X target again and again, coming from below and from above in
turn, and report how far apart the landings are. A plan of one's own: it lives in its own
package and imports only test_plans (the plan API) and the drivers' vocabulary."""

from __future__ import annotations

from test_plans import (Limit, Measurement, Option, Plan, PlanContext, PlanFigure, Section, Table, error_stats, label,
                        move_and_wait, reference_after_dwell, target_row, tolerance)
from test_plans.drawing import band, colour, new_figure


class Repeatability(Plan):
    """Repeatability: one X target N times from alternating sides, the spread of the landings."""

    name = "repeatability"
    options = {
        "count": Option(10, int, 2, 1000, help="landings on the target"),
        "target_mm": Option(5.0, float, -30.0, 30.0, help="the target"),
        "approach_mm": Option(2.0, float, 0.01, 9.0, help="each landing starts this far below or above the target"),
        "max_spread_um": Option(2.0, float, 0.001, 1000.0, help="the limit on the spread (largest - smallest landing)"),
        "tolerance_um": tolerance(),
    }

    def total_steps(self, options: dict) -> int:
        return int(options["count"])

    def run(self, ctx: PlanContext) -> dict:
        target, approach = float(ctx.options["target_mm"]) * 1e-3, float(ctx.options["approach_mm"]) * 1e-3
        stage_ticks = 0
        for index in range(int(ctx.options["count"])):
            side = -1 if index % 2 == 0 else 1  # even landings come from below, odd ones from above
            move_and_wait(ctx, {"X": target + side * approach})  # the start: not scored
            results = move_and_wait(ctx, {"X": target})
            ticks, reference = reference_after_dwell(ctx, results)
            stage_ticks += ticks
            ctx.record_target(target_row(ctx, self.name, "X", index, target, results["X"], reference["X"]))
            ctx.advance(1)
        return {"stage_ticks": stage_ticks}  # what is not in the rows: extras.json keeps it

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        errors, below = rows["error_um"], rows["index"] % 2 == 0
        return {"X": error_stats(errors, float(options["tolerance_um"])),
                "spread_um": float(errors.max() - errors.min()),
                "from_below_um": float(errors[below].mean()), "from_above_um": float(errors[~below].mean())}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        count = int(options["count"])
        return [Measurement("landings scored", summary["X"]["n"], "", Limit(count, count)),
                Measurement("spread", summary["spread_um"], "um", Limit(0.0, float(options["max_spread_um"]))),
                Measurement("landings within tolerance", summary["X"]["pct_within_tol"], "%", Limit(100.0, 100.0))]

    def report_sections(self, summary: dict) -> list[Section]:
        rows = [[label(c), str(s["X"]["n"]), f"{s['X']['mean_um']:+.3f}", f"{s['X']['std_um']:.3f}",
                 f"{s['spread_um']:.3f}", f"{s['from_below_um']:+.3f}", f"{s['from_above_um']:+.3f}"]
                for c, s in summary["controllers"].items()]
        header = ["controller", "landings", "mean (um)", "std (um)", "spread (um)", "from below (um)", "from above (um)"]
        return [Section("Repeatability", ["Where the stage landed on the same target, coming from either side.",
                                          Table(header, rows)])]

    def figures(self, rows, summary: dict, extras: dict) -> list[PlanFigure]:
        figure = new_figure("repeatability", figsize=(7, 3.5))
        ax = figure.subplots()
        band(ax)
        for i, controller in enumerate(summary["controllers"]):
            mine = rows[rows["controller"] == controller]
            ax.plot(mine["index"], mine["error_um"], "o-", color=colour(controller, i), label=label(controller))
        ax.set_xlabel("landing (even: from below, odd: from above)")
        ax.set_ylabel("error (um)")
        ax.legend(fontsize=8)
        return [PlanFigure("repeatability", "Each landing's error against the reference sensor", figure)]
