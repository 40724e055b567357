"""profile: X from 0 to 20 mm on the trapezoid profile, tracking error against the profile (Fig. 13)."""

from __future__ import annotations

import numpy as np

from drivers import AxisState

from .base import TS, Limit, Measurement, Plan, PlanContext, reference_after_dwell, target_row
from .drawing import colour, new_figure
from .options import TRAVEL_MM, Option, tolerance
from .report import PlanFigure, Section, Table, label
from .scoring import error_stats


class ProfileFollowing(Plan):
    """Fig. 13: X from 0 on the trapezoid profile, the tracking error against the profile."""

    name = "profile"
    options = {"distance_mm": Option(20.0, float, 0.001, TRAVEL_MM, help="the move's length from 0"),
               "max_tracking_error_um": Option(15.0, float, 0.001, 1e4, help="the limit on the peak tracking error"),
               # the paper's complaint about the PID is the jitter one feels while it moves (Section II)
               "max_speed_ripple_mm_s": Option(2.0, float, 0.001, 1e4,
                                               help="the limit on the speed's std at cruise (the jitter)"),
               "tolerance_um": tolerance()}

    def total_steps(self, options: dict) -> int:
        return 1

    def run(self, ctx: PlanContext) -> dict:
        target = float(ctx.options["distance_mm"]) * 1e-3
        ctx.client.move_and_wait("X", 0.0)
        ctx.client.set_telemetry_rate(1)  # every sample while it moves
        try:
            ctx.client.move("X", target)
            done = ctx.client.wait_done("X")
        finally:
            ctx.client.set_telemetry_rate(ctx.options.get("telemetry_divider", 0))
        start = done.tick - done.settle_ticks
        trace = ctx.telemetry(start, done.tick)
        ticks, reference = reference_after_dwell(ctx, {"X": done})
        ctx.record_target(target_row(ctx, self.name, "X", 0, target, done, reference["X"]))
        ctx.advance(1)
        moving = trace["X.state"] == AxisState.MOVING
        error = (trace["X.reference"] - trace["X.profile"])[moving] * 1e6
        speed = np.diff(trace["X.reference"]) / (np.diff(trace["tick"]) * TS)
        cruise = moving[1:] & (trace["X.profile"][1:] > 0.25 * target) & (trace["X.profile"][1:] < 0.75 * target)
        every = max(1, len(trace["tick"]) // 1500)  # a light copy of the trace for the report's figure
        return {
            "stage_ticks": ticks,
            "trace": {"t_s": [round(float(t - start) * TS, 6) for t in trace["tick"][::every]],
                      "profile_mm": [round(float(p) * 1e3, 6) for p in trace["X.profile"][::every]],
                      "reference_mm": [round(float(r) * 1e3, 6) for r in trace["X.reference"][::every]]},
            "samples": int(moving.sum()),
            "peak_tracking_error_um": float(np.abs(error).max()) if error.size else float("nan"),
            "rms_tracking_error_um": float(np.sqrt(np.mean(error ** 2))) if error.size else float("nan"),
            "speed_ripple_mm_s": float(np.std(speed[cruise]) * 1e3) if cruise.any() else float("nan"),
        }

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        keys = ("samples", "peak_tracking_error_um", "rms_tracking_error_um", "speed_ripple_mm_s")
        return {"X": error_stats(rows["error_um"], float(options["tolerance_um"]))} | {k: extra[k] for k in keys if k in extra}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        return [Measurement("peak tracking error", summary.get("peak_tracking_error_um", float("nan")), "um",
                            Limit(0.0, float(options["max_tracking_error_um"]))),
                Measurement("speed ripple at cruise", summary.get("speed_ripple_mm_s", float("nan")), "mm/s",
                            Limit(0.0, float(options["max_speed_ripple_mm_s"]))),
                Measurement("final error", abs(summary["X"]["mean_um"]), "um", Limit(0.0, float(options["tolerance_um"])))]

    def report_sections(self, summary: dict) -> list[Section]:
        nan = float("nan")
        rows = [[label(c), f"{s.get('peak_tracking_error_um', nan):.2f}", f"{s.get('rms_tracking_error_um', nan):.2f}",
                 f"{s.get('speed_ripple_mm_s', nan):.2f}", f"{s['X']['mean_um']:+.2f}"]
                for c, s in summary["controllers"].items()]
        header = ["controller", "peak tracking error (um)", "rms (um)", "speed ripple at cruise (mm/s)", "final error (um)"]
        return [Section("Fig. 13: following the trapezoid profile, 0 -> 20 mm", [Table(header, rows)])]

    def figures(self, rows, summary: dict, extras: dict) -> list[PlanFigure]:
        traces = {c: extras[c]["trace"] for c in summary.get("controllers", {}) if isinstance(extras.get(c), dict)
                  and extras[c].get("trace")}
        if not traces:
            return []
        figure = new_figure("fig13-tracking", figsize=(9, 6))
        top, bottom = figure.subplots(2, 1, sharex=True)
        for j, (controller, trace) in enumerate(traces.items()):
            t = np.asarray(trace["t_s"])
            profile, reference = np.asarray(trace["profile_mm"]), np.asarray(trace["reference_mm"])
            if j == 0:
                top.plot(t, profile, color="black", ls="--", lw=1, label="profile")
            top.plot(t, reference, color=colour(controller, j), lw=1, label=label(controller))
            bottom.plot(t, (reference - profile) * 1e3, color=colour(controller, j), lw=1, label=label(controller))
        top.set_ylabel("position (mm)")
        top.legend(fontsize=8)
        top.set_title("Fig. 13: following the trapezoid profile", fontsize=10)
        bottom.set_ylabel("reference - profile (um)")
        bottom.set_xlabel("stage time from the move's start (s)")
        bottom.legend(fontsize=8)
        caption = "Fig. 13: the profile, the reference sensor's position and the tracking error while moving"
        return [PlanFigure("fig13-tracking", caption, figure)]
