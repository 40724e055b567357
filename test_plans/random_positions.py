"""random: random X targets in +-38 mm, steady state 500 ms after the move stops, scored like Table III."""

from __future__ import annotations

from .base import (DWELL_S, PAPER, TS, Limit, Measurement, Plan, PlanContext, move_and_wait, reference_after_dwell,
                   return_to, settings_note, target_row)
from .drawing import histograms, tolerance_of
from .options import TRAVEL_MM, Option, tolerance
from .report import PlanFigure, Section, Table, label
from .scoring import error_stats, failures
from .targets import random_targets

# Table III: failures of 1000 random X targets (count, %)
PAPER_TABLE3 = {"pid": (12, 1.2), "smc-ft": (0, 0.0), "stepper": (1, 0.1)}  # stepper: the Keyence VHX-6000
PAPER_TABLE3_N = 1000
PAPER_SPAN_MM = 38.0  # Table III's targets: uniform in +-38 mm
TABLE3_BANDS = {"pid": Limit(0.5, 3.0), "smc-ft": Limit(0.0, 0.0), "stepper": Limit(0.0, 0.3)}  # % of targets failed, as close as "reproduces" is


class RandomPositions(Plan):
    """Table III: random X targets, the steady state 500 ms after each move stops."""

    name = "random"
    options = {"count": Option(1000, int, 1, 100_000, help="number of targets"),
               "span_mm": Option(PAPER_SPAN_MM, float, 0.001, TRAVEL_MM, help="targets uniform in +-span_mm"),
               "tolerance_um": tolerance()}

    def targets(self, options: dict, seed: int):
        return random_targets(int(options["count"]), seed=seed, span=float(options["span_mm"]) * 1e-3)

    def total_steps(self, options: dict) -> int:
        return int(options["count"])

    def target_of(self, options: dict, seed: int) -> dict[tuple[str, int], float]:
        return {("X", index): float(t) for index, t in enumerate(self.targets(options, seed))}

    def run(self, ctx: PlanContext) -> dict:
        stage_ticks = 0
        targets = self.targets(ctx.options, ctx.seed)
        for index, target in enumerate(targets):
            if ctx.skips(index, {"X": float(target)}):
                stage_ticks += max(ctx.done[(axis, index)] for axis in ("X",)) + int(round(DWELL_S / TS))
                ctx.advance(1)
                continue
            if index and ctx.skips(index - 1, ("X",)):  # resumed: from where the last finished target left it
                return_to(ctx, {"X": float(targets[index - 1])})
            results = move_and_wait(ctx, {"X": float(target)})
            ticks, reference = reference_after_dwell(ctx, results)
            stage_ticks += ticks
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

    def paper_note(self, options: dict) -> str | None:
        if note := settings_note(options):
            return note
        if int(options.get("count", 0)) != PAPER_TABLE3_N:
            return (f"this run has {options.get('count')} targets; the paper's Table III has {PAPER_TABLE3_N}, "
                    f"so its columns are shown for reference, not compared")
        if float(options.get("span_mm", PAPER_SPAN_MM)) != PAPER_SPAN_MM:
            return (f"this run's targets are within +-{options.get('span_mm')} mm; the paper's Table III's are within "
                    f"+-{PAPER_SPAN_MM:g} mm, so its columns are shown for reference, not compared")
        return None

    def paper_measurements(self, controller: str, summary: dict, options: dict) -> list[Measurement]:
        if controller not in TABLE3_BANDS:
            return []
        s = summary["X"]
        pct = 100.0 * len(s["failures"]) / max(s["n"], 1)
        return [Measurement("X % failed like Table III", pct, "%", TABLE3_BANDS[controller], PAPER)]

    def report_sections(self, summary: dict) -> list[Section]:
        rows, details = [], []
        for controller, per_axis in summary["controllers"].items():
            s = per_axis["X"]
            fails = s["failures"]
            p = PAPER_TABLE3.get(controller)
            rows.append([label(controller), str(s["n"]), str(len(fails)), f"{100.0 * len(fails) / max(s['n'], 1):.1f}",
                         *([str(p[0]), f"{p[1]:.1f}"] if p else ["-", "-"])])
            if fails:
                missed = [[f"{f['target_mm']:.3f}", f"{f['error_um']:+.1f}"] for f in fails]
                details += [f"{label(controller)}: failed targets", Table(["target (mm)", "error (um)"], missed)]
        header = ["controller", "n", "failures", "%", f"paper failures (of {PAPER_TABLE3_N})", "paper %"]
        return [Section("Table III: failures of random X movements", [Table(header, rows), *details])]

    def figures(self, rows, summary: dict, extras: dict) -> list[PlanFigure]:
        spread = histograms(rows, summary, ("X",), "random-histograms", log=True)
        caption = f"Table III: the error histograms of the random targets; dashed: +-{tolerance_of(summary):g} um"
        return [PlanFigure("random-histograms", caption, spread)] if spread is not None else []
