"""Real-time factor of the simulated stage: simulated seconds per wall second.

One axis, SMC with fine tuning, through a fixed move sequence (the first Fig. 11
passes, k = 1..K), each move followed by the 500 ms dwell the plans wait before
scoring; and the same moves back to back without the dwell (the work that cannot
be skipped). Median of several runs, measured in one go. The factor per CPU second
is quoted too: on a loaded machine it moves less than the wall-clock one.

    python benchmarks/sim_speed.py [--runs 5] [--max-multiple 12]
    python benchmarks/sim_speed.py --against /tmp/before [--rounds 7]

--against TREE compares this checkout with another (e.g. `git worktree add /tmp/before
main`): one run of each per round, alternating which goes first, each in its own
process with that tree first on PYTHONPATH; medians of both and their ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from plant_sim.model import TS, Stage
from test_plans.targets import fig11_targets

HERE = Path(__file__).resolve().parent.parent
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


def compare(against: Path, rounds: int, max_multiple: int) -> None:
    trees = {"before": against.resolve(), "after": HERE}
    got: dict[str, dict[str, list]] = {name: {label: [] for label, _ in CASES} for name in trees}
    for r in range(rounds):
        for name in (("before", "after") if r % 2 == 0 else ("after", "before")):
            env = os.environ | {"PYTHONPATH": str(trees[name])}
            done = subprocess.run([sys.executable, __file__, "--runs", "1", "--max-multiple", str(max_multiple), "--json"],
                                  env=env, cwd=trees[name], capture_output=True, text=True, check=True)
            for label, pairs in json.loads(done.stdout).items():
                got[name][label] += pairs
    print(f"before = {trees['before']}, after = {trees['after']}: {rounds} alternating rounds, "
          f"fig11 k = 1..{max_multiple}, X, smc-ft")
    for label, _ in CASES:
        for which, clock in ((0, "wall"), (1, "CPU")):
            b, a = _median(got["before"][label], which), _median(got["after"][label], which)
            print(f"{label:22s} {clock:4s}: before median {b:4.0f}x, after median {a:4.0f}x, after/before {a / b:.3f} "
                  f"(before {', '.join(f'{p[which]:.0f}' for p in got['before'][label])}; "
                  f"after {', '.join(f'{p[which]:.0f}' for p in got['after'][label])})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--max-multiple", type=int, default=12)
    parser.add_argument("--against", type=Path, help="another checkout to compare with, run for run")
    parser.add_argument("--rounds", type=int, default=7, help="with --against: runs of each tree")
    parser.add_argument("--json", action="store_true", help="print the raw (wall, CPU) factors as JSON")
    args = parser.parse_args()
    if args.against:
        compare(args.against, args.rounds, args.max_multiple)
        return
    results = measure(args.runs, args.max_multiple)
    if args.json:
        print(json.dumps(results))
        return
    n = len(fig11_targets(args.max_multiple))
    for label, pairs in results.items():
        print(f"{label:22s}: {n} moves, real-time factor median {_median(pairs, 0):.0f}x "
              f"(runs: {', '.join(f'{p[0]:.0f}' for p in pairs)}; per CPU second {_median(pairs, 1):.0f}x)")


if __name__ == "__main__":
    main()
