"""tile-scan: the tile scans of Table IV, cases I-IV: FOV steps over the scan area, settle,
5 ms exposure per tile; total scan time per controller in stage time. Case IV is the one the
paper timed on the stepper stage (Keyence VHX-6000) against the SMC stage."""

from __future__ import annotations

import math

from .base import TS, Limit, Measurement, PlanContext, move_and_wait, return_to, target_row
from .options import Option, tolerance

# case: (FOV x, FOV y, scan area x, scan area y) in mm, and the paper's times (counterpart, SMC) in s
CASES = {
    "I": ((1.0, 0.75, 10.0, 7.5), (98.0, 51.0)),
    "II": ((2.0, 1.5, 20.0, 15.0), (96.0, 58.0)),
    "III": ((5.0, 3.75, 50.0, 37.5), (100.0, 67.0)),
    "IV": ((3.4, 2.5, 14.0, 15.0), (31.0, 37.0)),  # its counterpart is the stepper stage, not the PID
}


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
    (fx, fy, ax, ay), _ = CASES[case]
    xs, ys = _centres(fx, ax), _centres(fy, ay)
    out = []
    for j, y in enumerate(ys):
        row = xs if j % 2 == 0 else xs[::-1]
        out += [(x * 1e-3, y * 1e-3) for x in row]
    return out


def case_list(text: str) -> list[str]:
    return [c.strip() for c in str(text).split(",") if c.strip()]


def _bad_cases(text: str) -> str | None:
    cases = case_list(text)
    if not cases or set(cases) - set(CASES) or len(set(cases)) != len(cases):
        return f"cases is a comma list of distinct cases out of {', '.join(CASES)}, not {text!r}"
    return None


class TileScan:
    name = "tile-scan"
    options = {"cases": Option("I,II,III", str, check=_bad_cases, help="a comma list out of I, II, III, IV"),
               "exposure_ms": Option(5.0, float, 0.0, 1000.0), "tolerance_um": tolerance()}
    defaults = {name: option.default for name, option in options.items()}

    def cases(self, options: dict) -> list[str]:
        return case_list(options["cases"])

    def total_steps(self, options: dict) -> int:
        return sum(len(tiles(c)) for c in self.cases(options))

    def run(self, ctx: PlanContext) -> dict:
        exposure = int(round(float(ctx.options["exposure_ms"]) * 1e-3 / TS))
        times, index = {}, 0
        for case in self.cases(ctx.options):
            scan = tiles(case)
            move_and_wait(ctx, {"X": scan[0][0], "Y": scan[0][1]})
            here = scan[0]
            ticks = 0
            behind = False  # resumed without replay: tiles skipped, the stage not where the next one starts
            for x, y in scan:
                wanted = {axis: t for axis, t, now in (("X", x, here[0]), ("Y", y, here[1])) if t != now}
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
                        if (axis, index) not in ctx.done:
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
                "pct_within_2um": float(100.0 * within.mean()) if len(rows) else float("nan")}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        out = [Measurement(f"case {c} scan time", t, "s") for c, t in summary["case_times_s"].items()]
        out.append(Measurement("tiles within tolerance", summary["pct_within_2um"], "%", Limit(100.0, 100.0)))
        return out
