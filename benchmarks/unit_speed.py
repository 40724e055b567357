"""One simulated unit, the way a campaign runs it: fig11 (k = 1..250, X and Y together)
with smc-ft on the direct Stage API (rig.campaign.run_task: no bus), timed; and its
Table II figures with the stage's integrator (RK4, 2 sub-steps per Ts, 4 per unit of
bristle stiffness) and with a faster candidate (1 and 3) against the reference: the
stage's integrator at twice the sub-steps.

    .venv/bin/python benchmarks/unit_speed.py [--runs 3] [--max-multiple 250]

Prints the wall time (median of --runs; the CPU time too, which moves less when the
machine is loaded) for both, and per axis the mean, std and share within +-2 um of each
integrator, with the differences to the reference (goal: within 0.02 um and 0.1
percentage point). Any change of step lands targets differently (the landing is chaotic):
the differences are of the order of the figures' own sampling error, ~0.01 um.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from plant_sim.model.params import StageParams
from plant_sim.model.stage import load_kernels
from rig import campaign, runner
from test_plans.scoring import error_stats

FAST = {"substeps": 1, "stiff_substeps": 3.0}
GOAL_UM, GOAL_PCT = 0.02, 0.1


def one_unit(integrator: dict, max_multiple: int, seed: int = 0):
    """(wall s, CPU s, per-axis Table II figures) of fig11 smc-ft on one unit."""
    options = runner.plan_options("fig11", {"max_multiple": max_multiple})
    task = campaign.Task("fig11", "smc-ft", 0)
    wall, cpu = time.perf_counter(), time.process_time()
    targets, summary = campaign.run_task(task, {"seed": seed, **integrator}, options)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    if summary["error"].iloc[0]:
        raise SystemExit(f"the unit failed: {summary['error'].iloc[0]}")
    return wall, cpu, {axis: error_stats(targets.loc[targets["axis"] == axis, "error_um"]) for axis in ("X", "Y")}


def timed(label: str, integrator: dict, runs: int, max_multiple: int) -> dict:
    results = [one_unit(integrator, max_multiple) for _ in range(runs)]
    walls, cpus = [r[0] for r in results], [r[1] for r in results]
    print(f"{label:34s}: wall median {statistics.median(walls):5.1f} s (runs {', '.join(f'{w:.1f}' for w in walls)}), "
          f"CPU median {statistics.median(cpus):5.1f} s", flush=True)
    return results[0][2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--max-multiple", type=int, default=250)
    args = parser.parse_args()
    stage = StageParams()
    reference_integrator = {"substeps": 2 * stage.substeps, "stiff_substeps": stage.stiff_substeps}
    print(f"fig11 k = 1..{args.max_multiple}, X and Y, smc-ft, one unit (seed 0) on the direct API; "
          f"load average {os.getloadavg()[0]:.1f} at start")
    load_kernels()
    one_unit({}, 1)  # every kernel loaded (or compiled) before the clock starts
    figures = {
        f"this stage (substeps {stage.substeps}, {stage.stiff_substeps:g} per stiffness)": timed(
            "this stage's integrator", {}, args.runs, args.max_multiple),
        f"fast (substeps {FAST['substeps']}, {FAST['stiff_substeps']:g} per stiffness)": timed(
            "fast candidate", FAST, args.runs, args.max_multiple),
    }
    reference = timed("reference (twice the sub-steps)", reference_integrator, 1, args.max_multiple)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    for axis in ("X", "Y"):
        ref = reference[axis]
        print(f"Table II {axis}, reference: mean {ref['mean_um']:+.4f} um, std {ref['std_um']:.4f} um, "
              f"within +-2 um {ref['pct_within_2um']:.2f} %")
        for label, got in figures.items():
            s = got[axis]
            d_mean, d_std = s["mean_um"] - ref["mean_um"], s["std_um"] - ref["std_um"]
            d_pct = s["pct_within_2um"] - ref["pct_within_2um"]
            ok = abs(d_mean) <= GOAL_UM and abs(d_std) <= GOAL_UM and abs(d_pct) <= GOAL_PCT
            print(f"  [{'ok ' if ok else 'OFF'}] {label:42s}: mean {s['mean_um']:+.4f} ({d_mean:+.4f}), "
                  f"std {s['std_um']:.4f} ({d_std:+.4f}), within {s['pct_within_2um']:.2f} % ({d_pct:+.2f})")


if __name__ == "__main__":
    main()
