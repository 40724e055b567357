"""The paper's third system, the stepper stage (Keyence VHX-6000, open loop), on the simulated
stepper stage through its direct API (no bus): Table III's VHX-6000 row (1000 random X targets,
read 500 ms after each move) and Table IV case IV (the 14 x 15 mm tile scan, stepper against
the SMC stage with fine tuning). benchmarks/paper_figures.py prints these too.

    python benchmarks/stepper.py [--count 1000] [--seed 0] [--seeds 10] [--json]

--seeds N also runs Table III for seeds 0..N-1 (other stages: other tight spots on the screws),
to show that one failure in 1000 is the stage's rate, not one seed's luck.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

from plant_sim.model import Stage
from plant_sim.model.stage import MoveDone
from plant_sim.model.stepper import StepperStage
from test_plans.base import DWELL_S
from test_plans.random_positions import PAPER_TABLE3, TABLE3_BANDS
from test_plans.scoring import error_stats, failures
from test_plans.targets import random_targets
from test_plans.tile_scan import PAPER_TABLE4, TABLE4_STEPPER_RATIO, tiles

EXPOSURE_S = 5e-3


def table3(count: int = 1000, seed: int = 0) -> dict:
    """Random X targets in +-38 mm, each read DWELL_S after its move: Table III's statistics,
    the failures, which way each failed move went and how many full steps the motor lost."""
    stage = StepperStage(seed=seed)
    targets = random_targets(count, seed=seed, span=38e-3)
    errors, came_in_minus = [], []
    previous = 0.0
    for target in targets:
        stage.move_and_wait("X", float(target))
        stage.run_for(DWELL_S)
        errors.append((stage.reference_m("X") - target) * 1e6)
        came_in_minus.append(target < previous)
        previous = target
    stats = error_stats(errors)
    stats["failures"] = failures(targets, errors)
    # every move ends travelling in +x (a move in -x overshoots and comes back): short is -x
    stats["failures_short"] = sum(1 for e in errors if e < -2.0)
    stats["failures_came_in_minus"] = sum(1 for e, m in zip(errors, came_in_minus) if abs(e) > 2.0 and m)
    stats["lost_steps"] = stage.lost_steps("X")
    return stats


def _wait_all(stage, axes) -> dict:
    done: dict = {}
    while set(done) != set(axes):
        for event in stage.run(1_000_000, stop_on_event=True):
            if isinstance(event, MoveDone):
                done[event.axis] = event
    return done


def scan_time(stage, case: str) -> float:
    """The tile-scan plan's time (each move from command to done, then the exposure), in stage seconds."""
    scan = tiles(case)
    for axis, value in zip("XY", scan[0]):
        stage.move(axis, value)
    _wait_all(stage, "XY")
    here, seconds = scan[0], 0.0
    for tile in scan:
        moving = [axis for axis, now, new in zip("XY", here, tile) if now != new]
        for axis in moving:
            stage.move(axis, tile["XY".index(axis)])
        done = _wait_all(stage, moving)
        seconds += max((d.settle_time_s for d in done.values()), default=0.0) + EXPOSURE_S
        here = tile
    return seconds


def table4_case4(seed: int = 0) -> dict:
    smc = Stage(seed=seed)
    for axis in "XY":
        smc.set_controller(axis, "smc-ft")
    out = {"tiles": len(tiles("IV")), "stepper_s": scan_time(StepperStage(seed=seed), "IV"), "smc_ft_s": scan_time(smc, "IV")}
    out["ratio"] = out["stepper_s"] / out["smc_ft_s"]
    return out


def report(out: dict) -> None:
    if "stepper_table3" in out:
        s = out["stepper_table3"]
        fails = s["failures"]
        pct = 100.0 * len(fails) / s["n"]
        where = ", ".join(f"{f['error_um']:+.1f} um at {f['target_mm']:.3f} mm" for f in fails) or "none"
        ok = TABLE3_BANDS["stepper"].holds(pct) and all(-6 <= f["error_um"] <= -4 for f in fails) and s["lost_steps"] == 0
        paper = PAPER_TABLE3["stepper"]
        print(f"Table III [{'ok ' if ok else 'OFF'}] stepper {len(fails)} of {s['n']} fail ({pct:.1f} %): {where}; "
              f"{s['failures_short']} short in +x (the final approach; {s['failures_came_in_minus']} of them a move in -x); "
              f"lost steps {s['lost_steps']}; "
              f"mean {s['mean_um']:+.3f} std {s['std_um']:.3f} um   "
              f"goal {TABLE3_BANDS['stepper']} % (paper {paper[0]} of 1000, {paper[1]} %, -5 um)")
    if "stepper_table3_seeds" in out:
        runs = out["stepper_table3_seeds"]
        counts = [len(r["failures"]) for r in runs]
        sizes = [abs(f["error_um"]) for r in runs for f in r["failures"]]  # |error|
        span = f", {min(sizes):.1f}..{max(sizes):.1f} um" if sizes else ""
        signs = sorted({1 if f["error_um"] > 0 else -1 for r in runs for f in r["failures"]})
        print(f"          stepper over seeds 0..{len(runs) - 1}: failures {counts}, mean {sum(counts) / len(counts):.1f} "
              f"per {out['stepper_table3']['n']}{span}, signs {signs}; lost steps {sum(r['lost_steps'] for r in runs)}")
    if "stepper_table4" in out:
        t = out["stepper_table4"]
        _, _, _, paper_stepper, paper_smc = PAPER_TABLE4["IV"]
        ok = TABLE4_STEPPER_RATIO.holds(t["ratio"])
        print(f"Table IV [{'ok ' if ok else 'OFF'}] case IV ({t['tiles']} tiles): stepper {t['stepper_s']:.2f} s, "
              f"SMC + fine tuning {t['smc_ft_s']:.2f} s (stage time), ratio {t['ratio']:.3f}   "
              f"goal {TABLE4_STEPPER_RATIO} (paper {paper_stepper} s / {paper_smc} s = {paper_stepper / paper_smc:.3f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=10, help="Table III for seeds 0..N-1 too (0: not)")
    parser.add_argument("--json", action="store_true", help="print the raw numbers as JSON")
    args = parser.parse_args()
    out: dict = {"stepper_table3": table3(args.count, args.seed), "stepper_table4": table4_case4(args.seed)}
    if args.seeds:
        with ProcessPoolExecutor(2) as pool:
            runs = list(pool.map(table3, [args.count] * args.seeds, range(args.seeds)))
        out["stepper_table3_seeds"] = [{"seed": seed, "failures": r["failures"], "lost_steps": r["lost_steps"]}
                                       for seed, r in enumerate(runs)]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        report(out)


if __name__ == "__main__":
    main()
