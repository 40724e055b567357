"""Real-time factor of the simulated stage: simulated seconds per wall second.

One axis, SMC with fine tuning, through a fixed move sequence (the first Fig. 11
passes, k = 1..K), each move followed by the 500 ms dwell the plans wait before
scoring; and the same moves back to back without the dwell (the work that cannot
be skipped). Median of several runs, measured in one go.

    python benchmarks/sim_speed.py [--runs 5] [--max-multiple 12]
"""

from __future__ import annotations

import argparse
import statistics
import time

from plant_sim.model import TS, Stage
from test_plans.targets import fig11_targets


def one_run(targets, dwell_s: float) -> float:
    stage = Stage(seed=0)
    stage.set_controller("X", "smc-ft")
    start_tick, start = stage.tick, time.perf_counter()
    for target in targets:
        stage.move_and_wait("X", float(target))
        if dwell_s:
            stage.run_for(dwell_s)
    wall = time.perf_counter() - start
    return (stage.tick - start_tick) * TS / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--max-multiple", type=int, default=12)
    args = parser.parse_args()
    targets = fig11_targets(args.max_multiple)
    Stage(seed=0).move_and_wait("X", 1e-3)  # compile outside the timing
    for label, dwell in (("moves + 500 ms dwell", 0.5), ("moves back to back", 0.0)):
        factors = [one_run(targets, dwell) for _ in range(args.runs)]
        print(f"{label:22s}: {len(targets)} moves, real-time factor median {statistics.median(factors):.0f}x "
              f"(runs: {', '.join(f'{f:.0f}' for f in factors)})")


if __name__ == "__main__":
    main()
