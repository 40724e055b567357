"""The paper's figures (Lim & Yang, Tables II-IV, Fig. 9) and the two verdicts of a run:
does the stage meet the spec (+-2 um), and does it reproduce what the paper's stage did.

A plan's own measurements are spec limits (except the impulse plan's, which are Fig. 9's).
The paper measurements added here compare a controller with the paper's; they apply only
when the run used the paper's settings (the whole Fig. 11 sweep, 1000 random targets):
a k = 1..20 sweep has other step sizes than the paper's n = 5684 and is not compared.
"""

from __future__ import annotations

from test_plans.base import PAPER, SPEC, Limit, Measurement

# Table II: (mean um, std um, within +-2 um, %) of the n = 5684 targets of k = 1..250
PAPER_TABLE2 = {("X", "smc"): (-0.0331, 1.7486, 4605, 81.02), ("X", "smc-ft"): (-0.0217, 1.0553, 5684, 100.0),
                ("Y", "smc"): (0.2947, 1.5438, 4856, 85.43), ("Y", "smc-ft"): (0.2153, 1.1228, 5684, 100.0)}
PAPER_TABLE2_N, PAPER_FIG11_MAX_MULTIPLE = 5684, 250
# Table III: failures of 1000 random X targets (count, %)
PAPER_TABLE3 = {"pid": (12, 1.2), "smc-ft": (0, 0.0), "stepper": (1, 0.1)}  # stepper: the Keyence VHX-6000
PAPER_TABLE3_N = 1000
# Table IV: case: zoom, FOV X x Y (mm), scan area (mm), counterpart's time (s), SMC time (s); the
# counterpart is the DVM6's original PID in cases I-III, the stepper stage (Keyence VHX-6000) in case IV
PAPER_TABLE4 = {"I": ("10x", "1 x 0.75", "10 x 7.5", 98, 51), "II": ("5x", "2 x 1.5", "20 x 15", 96, 58),
                "III": ("2x", "5 x 3.75", "50 x 37.5", 100, 67), "IV": ("2.93x", "3.4 x 2.5", "14 x 15", 31, 37)}
PAPER_TABLE4_COUNTERPART = {"I": "pid", "II": "pid", "III": "pid", "IV": "stepper"}
PAPER_FIG9 = {"frictionless_final_um": 150, "friction_final_um": 6, "friction_peak_um": 12}

# How close "reproduces" is: the bands benchmarks/paper_figures.py checks the simulator against
TABLE2_BANDS = {"smc": {"pct": Limit(70.0, 90.0), "std": Limit(1.2, 2.2)},
                "smc-ft": {"pct": Limit(100.0, 100.0), "std": Limit(0.0, 1.3)}}
TABLE3_BANDS = {"pid": Limit(0.5, 3.0), "smc-ft": Limit(0.0, 0.0), "stepper": Limit(0.0, 0.3)}  # % of targets failed
# Table IV case IV: the stepper stage's scan time over the SMC stage's (31 s / 37 s = 0.84 in the paper)
TABLE4_STEPPER_RATIO = Limit(0.74, 0.94)


def paper_settings_note(plan: str, options: dict) -> str | None:
    """Why this run is not compared with the paper's figures, or None when it is."""
    set_here = sorted({key.split(".")[0] for key in options if "." in key})
    if plan in ("fig11", "random") and set_here:
        return f"this run sets its own {', '.join(set_here)} settings; the paper's tables are for its Section IV ones"
    if plan in ("fig11", "random") and float(options.get("tolerance_um", 2.0)) != 2.0:
        return f"this run scores against +-{options.get('tolerance_um')} um; the paper's tables are for +-2 um"
    if plan == "fig11" and int(options.get("max_multiple", 0)) != PAPER_FIG11_MAX_MULTIPLE:
        return (f"this sweep is k = 1..{options.get('max_multiple')} only; the paper's Table II is k = 1..250 "
                f"(n = {PAPER_TABLE2_N}), so the paper's columns are shown for reference, not compared")
    if plan == "random" and int(options.get("count", 0)) != PAPER_TABLE3_N:
        return (f"this run has {options.get('count')} targets; the paper's Table III has {PAPER_TABLE3_N}, "
                f"so its columns are shown for reference, not compared")
    return None


def paper_measurements(plan: str, controller: str, summary: dict, options: dict) -> list[Measurement]:
    """The comparisons with the paper's stage that this controller's run admits."""
    if paper_settings_note(plan, options):
        return []
    out = []
    if plan == "fig11" and controller in TABLE2_BANDS:
        bands = TABLE2_BANDS[controller]
        for axis in ("X", "Y"):
            s = summary.get(axis)
            if s:
                out.append(Measurement(f"{axis} % within +-2 um like Table II", s["pct_within_2um"], "%", bands["pct"], PAPER))
                out.append(Measurement(f"{axis} std like Table II", s["std_um"], "um", bands["std"], PAPER))
    if plan == "random" and controller in TABLE3_BANDS:
        s = summary["X"]
        pct = 100.0 * len(s["failures"]) / max(s["n"], 1)
        out.append(Measurement("X % failed like Table III", pct, "%", TABLE3_BANDS[controller], PAPER))
    return out


def spec_verdict(measurements: list[Measurement]) -> str:
    """pass/fail on the spec limits; a plan with none (impulse) is judged on the paper's;
    one that scored nothing against a limit has not passed."""
    judged = [m for m in measurements if m.kind == SPEC and m.limit is not None] or \
             [m for m in measurements if m.limit is not None]
    return "pass" if judged and all(m.passed for m in judged) else "fail"


def paper_verdict(measurements: list[Measurement]) -> str:
    """reproduced / not reproduced / not compared (no paper figure applies to this run)."""
    paper = [m for m in measurements if m.kind == PAPER]
    if not paper:
        return "not compared"
    return "reproduced" if all(m.passed for m in paper) else "not reproduced"


def overall_paper_verdict(per_controller: dict[str, str]) -> str:
    compared = [v for v in per_controller.values() if v != "not compared"]
    if not compared:
        return "not compared"
    return "reproduced" if all(v == "reproduced" for v in compared) else "not reproduced"
