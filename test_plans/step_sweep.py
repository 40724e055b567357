"""fig11: the step sweep of Fig. 11, X and Y together, scored like Table II."""

from __future__ import annotations

import numpy as np

from .base import (DWELL_S, PAPER, TS, Limit, Measurement, Plan, PlanContext, move_and_wait, reference_after_dwell,
                   return_to, settings_note, target_row)
from .drawing import band, colour, controllers_drawn, histograms, new_figure, tolerance_of
from .options import Option, tolerance
from .report import PlanFigure, Section, Table, label
from .scoring import error_stats, failures
from .targets import fig11_targets

AXES = ("X", "Y")

# Table II: (mean um, std um, within +-2 um, %) of the n = 5684 targets of k = 1..250
PAPER_TABLE2 = {("X", "smc"): (-0.0331, 1.7486, 4605, 81.02), ("X", "smc-ft"): (-0.0217, 1.0553, 5684, 100.0),
                ("Y", "smc"): (0.2947, 1.5438, 4856, 85.43), ("Y", "smc-ft"): (0.2153, 1.1228, 5684, 100.0)}
PAPER_TABLE2_N, PAPER_MAX_MULTIPLE = 5684, 250
# How close "reproduces" is: the bands benchmarks/paper_figures.py checks the simulator against
TABLE2_BANDS = {"smc": {"pct": Limit(70.0, 90.0), "std": Limit(1.2, 2.2)},
                "smc-ft": {"pct": Limit(100.0, 100.0), "std": Limit(0.0, 1.3)}}


class StepSweep(Plan):
    """Fig. 11: steps of k x 80 um over +-20 mm, X and Y together, scored like Table II."""

    name = "fig11"
    options = {"max_multiple": Option(250, int, 1, 250, help="run k = 1..K only (k > 250: no step fits in 20 mm)"),
               "tolerance_um": tolerance()}

    def targets(self, options: dict):
        return fig11_targets(int(options["max_multiple"]))

    def total_steps(self, options: dict) -> int:
        return len(self.targets(options))

    def target_of(self, options: dict, seed: int) -> dict[tuple[str, int], float]:
        return {(axis, index): float(t) for index, t in enumerate(self.targets(options)) for axis in AXES}

    def run(self, ctx: PlanContext) -> dict:
        ctx.client.move_and_wait("X", 0.0)  # Step 1: zero, then sweep from there
        ctx.client.move_and_wait("Y", 0.0)
        stage_ticks = 0
        targets = self.targets(ctx.options)
        for index, target in enumerate(targets):
            if ctx.skips(index, {axis: float(target) for axis in AXES}):
                stage_ticks += max(ctx.done[(axis, index)] for axis in AXES) + int(round(DWELL_S / TS))
                ctx.advance(1)
                continue
            if index and ctx.skips(index - 1, AXES):  # resumed: from where the last finished target left it
                return_to(ctx, {axis: float(targets[index - 1]) for axis in AXES})
            results = move_and_wait(ctx, {axis: float(target) for axis in AXES})
            ticks, reference = reference_after_dwell(ctx, results)
            stage_ticks += ticks
            for axis in AXES:  # (on resume a replayed target: the rig checks it against the row it has)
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
            out.append(Measurement(f"{axis} within +-{options['tolerance_um']:g} um", s["pct_within_tol"], "%", Limit(100.0, 100.0)))
        return out

    def paper_note(self, options: dict) -> str | None:
        if note := settings_note(options):
            return note
        if int(options.get("max_multiple", 0)) != PAPER_MAX_MULTIPLE:
            return (f"this sweep is k = 1..{options.get('max_multiple')} only; the paper's Table II is k = 1..250 "
                    f"(n = {PAPER_TABLE2_N}), so the paper's columns are shown for reference, not compared")
        return None

    def paper_measurements(self, controller: str, summary: dict, options: dict) -> list[Measurement]:
        bands = TABLE2_BANDS.get(controller)
        if bands is None:
            return []
        out = []
        for axis in AXES:
            s = summary.get(axis)
            if s:
                out.append(Measurement(f"{axis} % within +-2 um like Table II", s["pct_within_tol"], "%", bands["pct"], PAPER))
                out.append(Measurement(f"{axis} std like Table II", s["std_um"], "um", bands["std"], PAPER))
        return out

    def report_sections(self, summary: dict) -> list[Section]:
        rows = []
        for axis in AXES:
            for controller, per_axis in summary["controllers"].items():
                s = per_axis.get(axis)
                if not s:
                    continue
                p = PAPER_TABLE2.get((axis, controller))
                paper = [f"{p[0]:+.4f}", f"{p[1]:.4f}", str(p[2]), f"{p[3]:.2f}"] if p else ["-"] * 4
                rows.append([axis, label(controller), str(s["n"]), f"{s['mean_um']:+.4f}", f"{s['std_um']:.4f}",
                             str(s["within_tol"]), f"{s['pct_within_tol']:.2f}", *paper])
        header = ["stage", "controller", "n", "mean (um)", "std (um)", f"within +-{tolerance_of(summary):g} um", "%",
                  f"paper (n = {PAPER_TABLE2_N}, k = 1..250) mean", "paper std", "paper within", "paper %"]
        return [Section("Table II: Fig. 11 step sweep", [Table(header, rows)])]

    def figures(self, rows, summary: dict, extras: dict) -> list[PlanFigure]:
        out, tolerance_um = [], tolerance_of(summary)
        if (errors := _errors_figure(rows, summary)) is not None:
            out.append(PlanFigure("fig11-errors", "Fig. 11/12: the error of every target of the sweep, per axis and "
                                                  f"controller; the band is +-{tolerance_um:g} um", errors))
        if (spread := histograms(rows, summary, AXES, "fig11-histograms")) is not None:
            out.append(PlanFigure("fig11-histograms", "Fig. 12: the error histograms without and with fine tuning, one "
                                  "bin per encoder count (errors beyond +-5 um in the end bins); "
                                  f"dashed: +-{tolerance_um:g} um", spread))
        return out


def _errors_figure(rows, summary: dict):
    controllers = controllers_drawn(rows, summary)
    if not controllers:
        return None
    figure = new_figure("fig11-errors", figsize=(4.5 * len(controllers), 5.5))
    axes = figure.subplots(2, len(controllers), sharex=True, sharey=True, squeeze=False)
    tolerance_um = tolerance_of(summary)
    limit = max(2 * tolerance_um, float(np.nanpercentile(np.abs(rows["error_um"]), 99.9)) * 1.1)
    for j, controller in enumerate(controllers):
        for i, axis in enumerate(AXES):
            ax = axes[i][j]
            mine = rows[(rows["controller"] == controller) & (rows["axis"] == axis)]
            band(ax, tolerance_um)
            outside = mine["error_um"].abs() > tolerance_um
            ax.plot(mine["index"], mine["error_um"], ".", ms=1.5, color=colour(controller, j), rasterized=True)
            ax.plot(mine["index"][outside], mine["error_um"][outside], ".", ms=2, color="black", rasterized=True)
            ax.set_ylim(-limit, limit)
            ax.set_title(f"{axis}, {label(controller)}: {100 * (1 - outside.mean()):.1f} % within", fontsize=9)
            if j == 0:
                ax.set_ylabel("error (um)")
            if i == 1:
                ax.set_xlabel("target number")
    return figure
