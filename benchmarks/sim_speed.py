"""Real-time factor of the simulated stage: simulated seconds per wall second.

One axis, SMC with fine tuning, through a fixed move sequence (the first Fig. 11
passes, k = 1..K), each move followed by the 500 ms dwell the plans wait before
scoring; and the same moves back to back without the dwell (the work that cannot
be skipped). Median of several runs, measured in one go. The factor per CPU second
is quoted too: on a loaded machine it moves less than the wall-clock one.

    python benchmarks/sim_speed.py [--runs 5] [--max-multiple 12]

Before vs after a change: benchmarks/before_after.py.
"""

from __future__ import annotations

import argparse
import statistics
import time

from plant_sim.model import TS, Stage
from test_plans.targets import fig11_targets

CASES = (("moves + 500 ms dwell", 0.5), ("moves back to back", 0.0))


def one_run(targets, dwell_s: float) -> tuple[float, float]:
    """(real-time factor by the wall clock, by this process' CPU time)."""
    stage = Stage(seed=0)
    stage.set_controller("X", "smc-ft")
    start_tick, start, cpu = stage.tick, time.perf_counter(), time.process_time()
    for target in targets:
        stage.move_and_wait("X", float(target))
        if dwell_s:
            stage.run_for(dwell_s)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    simulated = (stage.tick - start_tick) * TS
    return simulated / wall, simulated / cpu


def measure(runs: int, max_multiple: int) -> dict[str, list[tuple[float, float]]]:
    targets = fig11_targets(max_multiple)
    Stage(seed=0).move_and_wait("X", 1e-3)  # compile (or load) outside the timing
    return {label: [one_run(targets, dwell) for _ in range(runs)] for label, dwell in CASES}


def _median(pairs, which: int) -> float:
    return statistics.median(p[which] for p in pairs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--max-multiple", type=int, default=12)
    args = parser.parse_args()
    results = measure(args.runs, args.max_multiple)
    n = len(fig11_targets(args.max_multiple))
    for label, pairs in results.items():
        print(f"{label:22s}: {n} moves, real-time factor median {_median(pairs, 0):.0f}x "
              f"(runs: {', '.join(f'{p[0]:.0f}' for p in pairs)}; per CPU second {_median(pairs, 1):.0f}x)")


if __name__ == "__main__":
    main()
