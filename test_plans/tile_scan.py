"""tile-scan: the tile scans of Table IV, cases I-IV: FOV steps over the scan area, settle,
5 ms exposure per tile; total scan time per controller in stage time. Case IV is the one the
paper timed on the stepper stage (Keyence VHX-6000) against the SMC stage."""

from __future__ import annotations

import math

import numpy as np

from .base import TS, Limit, Measurement, Plan, PlanContext, move_and_wait, return_to, target_row
from .drawing import colour, new_figure
from .options import Option, tolerance
from .report import PlanFigure, Section, Table, label

# case: (FOV x, FOV y, scan area x, scan area y) in mm
CASES = {"I": (1.0, 0.75, 10.0, 7.5), "II": (2.0, 1.5, 20.0, 15.0), "III": (5.0, 3.75, 50.0, 37.5),
         "IV": (3.4, 2.5, 14.0, 15.0)}
# Table IV as the paper prints it: case: zoom, FOV X x Y (mm), scan area (mm), the counterpart's time (s), SMC
# time (s). The counterpart is the DVM6's original PID in cases I-III, the stepper stage (VHX-6000) in case IV.
PAPER_TABLE4 = {"I": ("10x", "1 x 0.75", "10 x 7.5", 98, 51), "II": ("5x", "2 x 1.5", "20 x 15", 96, 58),
                "III": ("2x", "5 x 3.75", "50 x 37.5", 100, 67), "IV": ("2.93x", "3.4 x 2.5", "14 x 15", 31, 37)}
PAPER_TABLE4_COUNTERPART = {"I": "PID", "II": "PID", "III": "PID", "IV": "VHX-6000 stepper"}
# case IV: the stepper stage's scan time over the SMC stage's (31 s / 37 s = 0.84 in the paper), as close as
# "reproduces" is (benchmarks/stepper.py)
TABLE4_STEPPER_RATIO = Limit(0.74, 0.94)


def _centres(fov: float, area: float) -> list[float]:
    """Tile centres along one axis (mm): as many tiles as cover the area; where the FOV does not
    divide it (case IV: 14 mm with 3.4 mm), spaced evenly so that neighbours overlap."""
    n = math.ceil(area / fov - 1e-9)
    if math.isclose(n * fov, area):
        return [-area / 2 + fov * (i + 0.5) for i in range(n)]
    pitch = (area - fov) / (n - 1)
    return [-area / 2 + fov / 2 + pitch * i for i in range(n)]


def tiles(case: str):
    """Tile centres (x, y) in metres, serpentine, centred on the origin."""
    fx, fy, ax, ay = CASES[case]
    xs, ys = _centres(fx, ax), _centres(fy, ay)
    out = []
    for j, y in enumerate(ys):
        row = xs if j % 2 == 0 else xs[::-1]
        out += [(x * 1e-3, y * 1e-3) for x in row]
    return out


def moves(case: str):
    """(x, y, {axis: target}) per tile of the scan: the axes that move to reach it from the tile
    before (none for the first: the stage is taken there before the scan starts)."""
    scan = tiles(case)
    here = scan[0]
    for x, y in scan:
        yield x, y, {axis: t for axis, t, now in (("X", x, here[0]), ("Y", y, here[1])) if t != now}
        here = (x, y)


def case_list(text: str) -> list[str]:
    return [c.strip() for c in str(text).split(",") if c.strip()]


def _bad_cases(text: str) -> str | None:
    cases = case_list(text)
    if not cases or set(cases) - set(CASES) or len(set(cases)) != len(cases):
        return f"cases is a comma list of distinct cases out of {', '.join(CASES)}, not {text!r}"
    return None


class TileScan(Plan):
    """Table IV: tile scans of cases I-IV (FOV steps, settle, exposure), total scan time in stage time."""

    name = "tile-scan"
    options = {"cases": Option("I,II,III", str, check=_bad_cases, help="a comma list out of I, II, III, IV (IV: the paper's stepper-stage case)"),
               "exposure_ms": Option(5.0, float, 0.0, 1000.0, help="the exposure of each tile"),
               "tolerance_um": tolerance()}

    def cases(self, options: dict) -> list[str]:
        return case_list(options["cases"])

    def total_steps(self, options: dict) -> int:
        return sum(len(tiles(c)) for c in self.cases(options))

    def target_of(self, options: dict, seed: int) -> dict[tuple[str, int], float]:
        tiles_before = 0
        out = {}
        for case in self.cases(options):
            for index, (_, _, wanted) in enumerate(moves(case), start=tiles_before):
                out.update({(axis, index): float(t) for axis, t in wanted.items()})
            tiles_before += len(tiles(case))
        return out

    def run(self, ctx: PlanContext) -> dict:
        exposure = int(round(float(ctx.options["exposure_ms"]) * 1e-3 / TS))
        times, index = {}, 0
        for case in self.cases(ctx.options):
            first = tiles(case)[0]
            move_and_wait(ctx, {"X": first[0], "Y": first[1]})
            here = first
            ticks = 0
            behind = False  # resumed without replay: tiles skipped, the stage not where the next one starts
            for x, y, wanted in moves(case):
                if ctx.skips(index, wanted):
                    ticks += max((ctx.done[(axis, index)] for axis in wanted), default=0) + exposure
                    behind, here, index = True, (x, y), index + 1
                    ctx.advance(1)
                    continue
                if behind:
                    return_to(ctx, {"X": here[0], "Y": here[1]})
                    behind = False
                results = move_and_wait(ctx, wanted) if wanted else {}
                # the scan's time is the stage's: each move from command to done, then the exposure
                ticks += max((r.settle_ticks for r in results.values()), default=0) + exposure
                if results:
                    at_tick = max(r.tick for r in results.values()) + exposure
                    for axis, result in results.items():
                        reference = ctx.reference.read(axis, at_tick)
                        row = target_row(ctx, self.name, axis, index, wanted[axis], result, reference)
                        ctx.record_target(row | {"case": case})
                here = (x, y)
                index += 1
                ctx.advance(1)
            times[case] = ticks * TS
        return {"stage_ticks": int(round(sum(times.values()) / TS)), "case_times_s": times}

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        within = rows["error_um"].abs() <= float(options["tolerance_um"])
        return {"case_times_s": extra.get("case_times_s", {}), "tiles_scored": int(len(rows)),
                "pct_within_tol": float(100.0 * within.mean()) if len(rows) else float("nan")}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        out = [Measurement(f"case {c} scan time", t, "s") for c, t in summary["case_times_s"].items()]
        moves = len(self.target_of(options, 0))  # a row per axis that moves to a tile
        out.append(Measurement("tile moves scored", summary["tiles_scored"], "", Limit(moves, moves)))
        out.append(Measurement("tiles within tolerance", summary["pct_within_tol"], "%", Limit(100.0, 100.0)))
        return out

    def extra_summary(self, controllers: dict) -> dict:
        cases = sorted({c for s in controllers.values() for c in s["case_times_s"]}, key=list(CASES).index)
        return {"cases": [{"case": c, "time_s": {k: s["case_times_s"][c] for k, s in controllers.items()}} for c in cases]}

    def report_sections(self, summary: dict) -> list[Section]:
        controllers = list(summary["controllers"])
        rows = []
        for case in summary.get("cases", []):
            zoom, fov, area, p_other, p_smc = PAPER_TABLE4.get(case["case"], ("", "", "", "", ""))
            counterpart = PAPER_TABLE4_COUNTERPART.get(case["case"])
            rows.append([case["case"], zoom, fov, area, *(f"{case['time_s'].get(c, float('nan')):.1f}" for c in controllers),
                         f"{p_other} ({counterpart})" if counterpart else "", str(p_smc)])
        header = ["case", "zoom", "FOV X x Y (mm)", "scan area (mm)", *(f"{label(c)} (s)" for c in controllers),
                  "paper counterpart (s)", "paper SMC (s)"]
        return [Section("Table IV: tile scan time (stage time)", [Table(header, rows)])]

    def figures(self, rows, summary: dict, extras: dict) -> list[PlanFigure]:
        cases = summary.get("cases", [])
        if not cases:
            return []
        controllers = list(summary.get("controllers", {}))
        series: list[tuple[str, list, str, str | None]]  # label, bar heights, colour, hatch
        series = [(label(c), [case["time_s"].get(c, np.nan) for case in cases], colour(c, i), None)
                  for i, c in enumerate(controllers)]
        series += [("paper counterpart (PID; IV: stepper)", [PAPER_TABLE4.get(case["case"], (0,) * 5)[3] for case in cases], "tab:red", "//"),
                   ("paper SMC", [PAPER_TABLE4.get(case["case"], (0,) * 5)[4] for case in cases], "tab:blue", "//")]
        figure = new_figure("table4-bars", figsize=(8, 4))
        ax = figure.subplots()
        width = 0.8 / len(series)
        x = np.arange(len(cases))
        for k, (name, values, hue, hatch) in enumerate(series):
            bars = ax.bar(x + (k - (len(series) - 1) / 2) * width, values, width, label=name, color=hue,
                          alpha=0.35 if hatch else 0.85, hatch=hatch, edgecolor=hue)
            ax.bar_label(bars, fmt="%.0f", fontsize=7)
        ax.set_xticks(x, [f"case {case['case']}" for case in cases])
        ax.set_ylabel("scan time (s, stage time)")
        ax.set_title("Table IV: tile scan time", fontsize=10)
        ax.legend(fontsize=8)
        return [PlanFigure("table4-bars", "Table IV: scan time per case, ours (stage time) beside the paper's", figure)]
