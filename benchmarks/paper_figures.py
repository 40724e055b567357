"""The paper's experiments on the simulated stage through its direct API (no bus):
Fig. 9 impulse, Table II (Fig. 11 sweep), Table III (1000 random targets),
Fig. 13 (profile following) and the integration step check. Prints what the
simulated stage issue asks to be shown.

    python benchmarks/paper_figures.py [--max-multiple 250] [--count 1000] [--only fig9,table2,...,stepper]
                                       [--params-json '{"friction.washboard_force": 0.55, ...}']

"stepper" is the stepper stage's Table III row and Table IV case IV (benchmarks/stepper.py).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import stepper
from plant_sim.model import StageParams
from plant_sim.model.calibration import direction_of_travel_bias, fig9, fig13, histogram_counts, scored_moves
from plant_sim.model.overrides import load_params_json
from test_plans.random_positions import TABLE3_BANDS
from test_plans.scoring import error_stats, failures
from test_plans.step_sweep import TABLE2_BANDS
from test_plans.targets import fig11_targets, random_targets


def _table2_cell(args):
    axis, controller, k, substeps, params = args
    targets = fig11_targets(k)
    errors = scored_moves(axis, controller, targets, params.with_(substeps=substeps))
    stats = error_stats(errors)
    stats["direction_bias_um"] = direction_of_travel_bias(targets, errors)
    stats["histogram"] = histogram_counts(errors)[0].tolist()
    return axis, controller, substeps, stats


def _table3_cell(args):
    controller, count, params = args
    targets = random_targets(count, seed=0)
    errors = scored_moves("X", controller, targets, params)
    stats = error_stats(errors)
    stats["failures"] = failures(targets, errors)
    return controller, stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-multiple", type=int, default=250)
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--only", default="fig9,table2,table3,fig13,step,stepper")
    parser.add_argument("--json", action="store_true", help="print the raw numbers as JSON")
    parser.add_argument("--params-json", help="stage parameters changed from the defaults (JSON text or file), "
                        "as plant-sim --params-json; the stepper's figures ignore them")
    args = parser.parse_args()
    parts = args.only.split(",")
    params = load_params_json(args.params_json) if args.params_json else StageParams()
    out = {}
    with ProcessPoolExecutor(2) as pool:
        if "fig9" in parts:
            out["fig9"] = fig9(params=params)
        if "table2" in parts or "step" in parts:
            n1 = params.substeps  # the stage's step, and half of it
            cells = [(a, c, args.max_multiple, n1, params) for a in "XY" for c in ("smc", "smc-ft")] if "table2" in parts else []
            if "step" in parts:
                cells += [("X", c, args.max_multiple, n, params) for c in ("smc", "smc-ft") for n in (n1, 2 * n1)
                          if (("X", c, args.max_multiple, n, params) not in cells)]
            results = {(a, c, n): s for a, c, n, s in pool.map(_table2_cell, cells)}
            if "table2" in parts:
                out["table2"] = {f"{c} {a}": results[(a, c, n1)] for a in "XY" for c in ("smc", "smc-ft")}
            if "step" in parts:
                out["step_halving"] = {
                    c: {key: abs(results[("X", c, 2 * n1)][key] - results[("X", c, n1)][key]) for key in ("mean_um", "std_um")}
                    for c in ("smc", "smc-ft")}
                out["step_substeps"] = n1
        if "table3" in parts:
            out["table3"] = dict(pool.map(_table3_cell, [("pid", args.count, params), ("smc-ft", args.count, params)]))
        if "stepper" in parts:
            stepper_table3 = pool.submit(stepper.table3, args.count)
            out["stepper_table4"] = stepper.table4_case4()
            out["stepper_table3"] = stepper_table3.result()
        if "fig13" in parts:
            out["fig13"] = [fig13(c, params=params) for c in ("pid", "smc-ft")]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        report(out)


PAPER_TABLE2 = {"smc X": (81.02, 1.7486), "smc Y": (85.43, 1.5438)}  # % within +-2 um, std: Table II without fine tuning


def _check(ok: bool) -> str:
    return "ok " if ok else "OFF"


def report(out: dict) -> None:
    if "fig9" in out:
        f = out["fig9"]
        print(f"Fig. 9  [{_check(abs(f['frictionless_final_um'] - 150) <= 5)}] frictionless final {f['frictionless_final_um']:.1f} um (goal 150 +- 5)")
        print(f"        [{_check(abs(f['friction_final_um'] - 6) <= 1.5)}] with friction final {f['friction_final_um']:.2f} um (goal 6 +- 1.5), "
              f"median of {f['places']} places, range {f['friction_final_range_um'][0]:.1f}..{f['friction_final_range_um'][1]:.1f}")
        print(f"        [{_check(abs(f['friction_peak_um'] - 12) <= 2)}] with friction peak {f['friction_peak_um']:.2f} um (goal 12 +- 2)")
    for key, s in out.get("table2", {}).items():
        ft = key.startswith("smc-ft")
        bands = TABLE2_BANDS["smc-ft" if ft else "smc"]  # the bands `rig run fig11` judges "paper reproduced" by
        ok = bands["pct"].holds(s["pct_within_tol"]) and bands["std"].holds(s["std_um"])
        goal = f"{bands['pct']} %, std {bands['std']} um"
        if not ft:  # and this axis' own row of the paper (issue 11)
            paper = PAPER_TABLE2[key]
            ok = ok and abs(s["pct_within_tol"] - paper[0]) <= 3 and abs(s["std_um"] - paper[1]) <= 0.2
            goal += f"; this axis {paper[0]:.2f} +- 3 %, std {paper[1]:.2f} +- 0.2"
        print(f"Table II [{_check(ok)}] {key:9s} n {s['n']}  mean {s['mean_um']:+.3f}  std {s['std_um']:.3f} um  "
              f"within +-2 um {s['within_tol']} ({s['pct_within_tol']:.2f} %)   goal {goal}")
    for key, s in out.get("table2", {}).items():
        ratio = s["direction_bias_um"] / s["std_um"]
        print(f"Fig. 12  [{_check(abs(ratio) <= 0.3)}] {key:9s} direction-of-travel bias (mean of error x sign of the move) "
              f"{s['direction_bias_um']:+.3f} um = {ratio:+.2f} std   goal |bias| <= 0.3 std")
    for key, s in out.get("table2", {}).items():
        counts = s["histogram"]
        top = max(counts) or 1
        print(f"Fig. 12  {key} histogram, 0.5 um bins from -4.5 um (end bins hold the outliers):")
        for i, c in enumerate(counts):
            lo = -4.5 + 0.5 * i
            print(f"    {lo:+5.1f}..{lo + 0.5:+5.1f} {c:5d} {'#' * round(40 * c / top)}")
    for c, d in out.get("step_halving", {}).items():
        print(f"Step     [{_check(max(d.values()) < 0.1)}] {c:6s} substeps {out['step_substeps']} -> {2 * out['step_substeps']} changes mean by {d['mean_um']:.3f} um, std by {d['std_um']:.3f} um (goal < 0.1)")
    for c, s in out.get("table3", {}).items():
        fails = s["failures"]
        pct = 100.0 * len(fails) / s["n"]
        if c == "pid":
            misses = sorted(abs(f["error_um"]) for f in fails)
            ok = TABLE3_BANDS["pid"].holds(pct) and all(7 <= m <= 17 for m in misses)
            span = f", misses {misses[0]:.1f}..{misses[-1]:.1f} um" if misses else ""
            print(f"Table III [{_check(ok)}] pid    {len(fails)} of {s['n']} fail ({pct:.1f} %){span}   "
                  f"goal {TABLE3_BANDS['pid']} %, 7-17 um")
            outer = all(abs(f["target_mm"]) >= 25 for f in fails)
            signs = {1 if f["error_um"] > 0 else -1 for f in fails}
            print(f"Table III [{_check(bool(fails) and outer and signs == {-1})}] pid    failures at |target| >= 25 mm: {outer}, "
                  f"signs {sorted(signs)}   goal all outer, all negative (paper: 25.6..37.9 mm, -7..-17 um)")
            for f in sorted(fails, key=lambda f: f["target_mm"]):
                print(f"    target {f['target_mm']:+9.3f} mm  error {f['error_um']:+6.1f} um")
        else:
            print(f"Table III [{_check(not fails)}] {c} {len(fails)} of {s['n']} fail   goal 0")
    stepper.report(out)
    for r in out.get("fig13", []):
        print(f"Fig. 13  {r['controller']:6s} peak tracking error {r['peak_tracking_error_um']:.1f} um, rms {r['rms_tracking_error_um']:.1f} um, "
              f"speed ripple at cruise {r['speed_ripple_mm_s']:.2f} mm/s, settled after {r['settle_time_s']:.3f} s")


if __name__ == "__main__":
    main()
