"""One simulated unit, the way a campaign runs it: fig11 (k = 1..250, X and Y together)
with smc-ft on the direct Stage API (rig.campaign.run_task: no bus, the campaign's options:
no landing traced), timed, and once more with rig run's landing traces; and its Table II
figures with the stage's integrator (RK4, 1 sub-step per Ts, at least 1 per unit of
bristle stiffness; at rest once the creep left is under 0.1 nm), with the one of
PARAMS_VERSION 2026.12-5 (1 and 3) and with the one before it (2 and 4), both at rest only
below 1 nm/s as they were, against the reference: that one at twice the sub-steps (4 and 4),
its creep integrated to its end too.

    .venv/bin/python benchmarks/unit_speed.py [--runs 3] [--max-multiple 250] [--before REV]

Prints the wall time (median of --runs; the CPU time too, which moves less when the
machine is loaded) for both, and per axis the mean, std and share within +-2 um of each
integrator, with the differences to the reference (goal: within 0.02 um and 0.1
percentage point). Any change of step lands targets differently (the landing is chaotic):
the differences are of the order of the figures' own sampling error, ~0.01 um.

With --before REV, first the same unit in REV's tree (a temporary git worktree) and in this
one, each run in a fresh process, the two trees alternating run by run so the machine's load
falls on both alike: CPU and wall medians, after/before, and whether the unit's per-target
rows are bit for bit the same in both (a hash of them).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plant_sim.model.params import StageParams
from plant_sim.model.stage import load_kernels
from rig import campaign, runner
from test_plans.scoring import error_stats

HERE = Path(__file__).resolve().parents[1]
STRICT_REST = {"rest_creep": 0.0}  # at rest only below 1 nm/s (before 2026.12-6): the creep integrated to its end
PREVIOUS = {"substeps": 1, "stiff_substeps": 3.0} | STRICT_REST  # the integrator and rest of 2026.12-5
BEFORE_IT = {"substeps": 2, "stiff_substeps": 4.0} | STRICT_REST  # those before 2026.12-5
REFERENCE = {"substeps": 4, "stiff_substeps": 4.0} | STRICT_REST  # it, at twice the sub-steps
# one unit in a fresh process of either tree (run_task has kept its signature): CPU, wall, rows' hash
ONE_UNIT = """
import hashlib, json, sys, time
import pandas as pd
from rig import campaign, runner
task = campaign.Task("fig11", "smc-ft", 0)
as_campaign = getattr(campaign, "CAMPAIGN_OPTIONS", {})  # (a tree from before it: the campaign traced the landings)
campaign.run_task(task, {"seed": 0}, runner.plan_options("fig11", as_campaign | {"max_multiple": 1}))  # every kernel loaded
options = runner.plan_options("fig11", as_campaign | {"max_multiple": int(sys.argv[1])})
wall, cpu = time.perf_counter(), time.process_time()
targets, summary = campaign.run_task(task, {"seed": 0}, options)
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
rows = hashlib.sha256(pd.util.hash_pandas_object(targets, index=False).to_numpy().tobytes())
rows.update(",".join(targets.columns).encode())
print(json.dumps({"wall": wall, "cpu": cpu, "rows": rows.hexdigest(), "n": len(targets), "error": summary["error"].iloc[0]}))
"""
GOAL_UM, GOAL_PCT = 0.02, 0.1
GOAL_S = 6.0  # the full unit's wall time (issue 13)


def one_unit(integrator: dict, max_multiple: int, seed: int = 0, landings: bool = False):
    """(wall s, CPU s, per-axis Table II figures) of fig11 smc-ft on one unit, with the campaign's
    options (or with rig run's landing traces)."""
    given = {"max_multiple": max_multiple} | ({} if landings else campaign.CAMPAIGN_OPTIONS)
    options = runner.plan_options("fig11", given)
    task = campaign.Task("fig11", "smc-ft", 0)
    wall, cpu = time.perf_counter(), time.process_time()
    targets, summary = campaign.run_task(task, {"seed": seed, **integrator}, options)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    if summary["error"].iloc[0]:
        raise SystemExit(f"the unit failed: {summary['error'].iloc[0]}")
    return wall, cpu, {axis: error_stats(targets.loc[targets["axis"] == axis, "error_um"]) for axis in ("X", "Y")}


def timed(label: str, integrator: dict, runs: int, max_multiple: int, goal_s: float | None = None,
          landings: bool = False) -> dict:
    results = [one_unit(integrator, max_multiple, landings=landings) for _ in range(runs)]
    walls, cpus = [r[0] for r in results], [r[1] for r in results]
    goal = "" if goal_s is None else f" (goal <= {goal_s:g} s: {'met' if statistics.median(walls) <= goal_s else 'MISSED'})"
    print(f"{label:44s}: wall median {statistics.median(walls):5.1f} s (runs {', '.join(f'{w:.1f}' for w in walls)}), "
          f"CPU median {statistics.median(cpus):5.1f} s{goal}", flush=True)
    return results[0][2]


def in_tree(tree: Path, max_multiple: int) -> dict:
    """ONE_UNIT run by this interpreter with `tree`'s sources first on the path."""
    done = subprocess.run([sys.executable, "-c", ONE_UNIT, str(max_multiple)], cwd=tree, capture_output=True, text=True,
                          env=os.environ | {"PYTHONPATH": str(tree)})
    if done.returncode != 0:
        raise SystemExit(f"{tree}: the unit failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.splitlines()[-1])


def before_after(rev: str, runs: int, max_multiple: int) -> None:
    with tempfile.TemporaryDirectory(prefix="unit-speed-") as tmp:
        before = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(before), rev], check=True)
        try:
            trees = {"before": before, "after": HERE}
            for tree in trees.values():  # numba caches and .pyc files, outside the timing
                in_tree(tree, 1)
            got: dict[str, list[dict]] = {name: [] for name in trees}
            for n in range(runs):
                for name, tree in (trees.items() if n % 2 == 0 else reversed(trees.items())):
                    got[name].append(in_tree(tree, max_multiple))
        finally:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(before)], check=False)
    print(f"before = {rev}, after = this working tree; {runs} runs each, alternating")
    median = {name: {key: statistics.median(r[key] for r in results) for key in ("cpu", "wall")}
              for name, results in got.items()}
    for key, label in (("cpu", "CPU "), ("wall", "wall")):
        b, a = median["before"][key], median["after"][key]
        print(f"  {label} median: before {b:5.1f} s ({', '.join(f'{r[key]:.1f}' for r in got['before'])}), "
              f"after {a:5.1f} s ({', '.join(f'{r[key]:.1f}' for r in got['after'])}): after/before {a / b:.2f}")
    hashes = {r["rows"] for results in got.values() for r in results}
    errors = {r["error"] for results in got.values() for r in results} - {""}
    print(f"  per-target rows ({got['after'][0]['n']}): "
          + ("bit for bit the same in every run of both trees" if len(hashes) == 1 else f"DIFFER ({len(hashes)} hashes)")
          + (f"; the unit failed: {errors}" if errors else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--max-multiple", type=int, default=250)
    parser.add_argument("--before", metavar="REV", help="also time the unit in this git revision's tree, alternating")
    args = parser.parse_args()
    if args.before:
        before_after(args.before, args.runs, args.max_multiple)
    stage = StageParams()
    print(f"fig11 k = 1..{args.max_multiple}, X and Y, smc-ft, one unit (seed 0) on the direct API; "
          f"load average {os.getloadavg()[0]:.1f} at start")
    load_kernels()
    one_unit({}, 1)  # every kernel loaded (or compiled) before the clock starts
    figures = {
        f"this stage (substeps {stage.substeps}, {stage.stiff_substeps:g}, creep to {stage.rest_creep:g} m)": timed(
            "this stage's integrator, as a campaign runs", {}, args.runs, args.max_multiple,
            GOAL_S if args.max_multiple == 250 else None),
        f"2026.12-5 (substeps {PREVIOUS['substeps']}, {PREVIOUS['stiff_substeps']:g}, rest at 1 nm/s)": timed(
            "the integrator and rest of 2026.12-5", PREVIOUS, args.runs, args.max_multiple),
        f"before it (substeps {BEFORE_IT['substeps']}, {BEFORE_IT['stiff_substeps']:g}, rest at 1 nm/s)": timed(
            "those before 2026.12-5", BEFORE_IT, 1, args.max_multiple),
    }
    timed("this stage, with rig run's landing traces", {}, args.runs, args.max_multiple, landings=True)
    reference = timed(f"reference (substeps {REFERENCE['substeps']}, {REFERENCE['stiff_substeps']:g}, rest at 1 nm/s)", REFERENCE, 1,
                      args.max_multiple)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    for axis in ("X", "Y"):
        ref = reference[axis]
        print(f"Table II {axis}, reference: mean {ref['mean_um']:+.4f} um, std {ref['std_um']:.4f} um, "
              f"within +-2 um {ref['pct_within_tol']:.2f} %")
        for label, got in figures.items():
            s = got[axis]
            d_mean, d_std = s["mean_um"] - ref["mean_um"], s["std_um"] - ref["std_um"]
            d_pct = s["pct_within_tol"] - ref["pct_within_tol"]
            ok = abs(d_mean) <= GOAL_UM and abs(d_std) <= GOAL_UM and abs(d_pct) <= GOAL_PCT
            print(f"  [{'ok ' if ok else 'OFF'}] {label:44s}: mean {s['mean_um']:+.4f} ({d_mean:+.4f}), "
                  f"std {s['std_um']:.4f} ({d_std:+.4f}), within {s['pct_within_tol']:.2f} % ({d_pct:+.2f})")


if __name__ == "__main__":
    main()
