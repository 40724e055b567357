"""Before vs after a change, measured in one go on the same machine: `benchmarks/sim_speed.py`
(each tree's own copy) and the wall time of `rig --help`, alternating the two trees round by
round so the machine's load falls on both alike. Prints medians and after/before ratios.

    python benchmarks/before_after.py REV [--rounds 5]

REV is checked out into a temporary git worktree; "after" is this checkout's working tree.
Both run with this interpreter (its installed dependencies) and their own sources first on
PYTHONPATH.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FACTOR = re.compile(r"^(.*?)\s*:.*median (\d+)x", re.M)
# sim_speed's back-to-back workload timed in CPU seconds of the process (steadier than wall time on
# a loaded machine); runs in either layout of plant_sim
CPU_SPEED = """
import time
try:
    from plant_sim.model import TS, Stage
except ImportError:
    from plant_sim import TS, Stage
from test_plans.targets import fig11_targets
Stage(seed=0).move_and_wait("X", 1e-3)
stage = Stage(seed=0)
stage.set_controller("X", "smc-ft")
tick, cpu = stage.tick, time.process_time()
for target in fig11_targets(12):
    stage.move_and_wait("X", float(target))
print((stage.tick - tick) * TS / (time.process_time() - cpu))
"""


def run(tree: Path, args: list[str]) -> tuple[float, float, str]:
    """(wall s, child CPU s, stdout) of `python ARGS` with `tree` first on the path."""
    env = os.environ | {"PYTHONPATH": str(tree)}
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"{tree}: python {' '.join(args)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return wall, (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime), done.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the 'before' git revision")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="before-") as tmp:
        before = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(before), args.rev], check=True)
        try:
            trees = {"before": before, "after": HERE}
            help_wall: dict[str, list[float]] = {k: [] for k in trees}
            speed: dict[tuple[str, str], list[float]] = {}
            for tree in trees.values():  # numba caches and .pyc files, outside the timing
                run(tree, ["benchmarks/sim_speed.py", "--runs", "1", "--max-multiple", "1"])
            for n in range(args.rounds):
                for name, tree in (trees.items() if n % 2 == 0 else reversed(trees.items())):
                    help_wall[name].append(run(tree, ["-m", "rig.cli", "--help"])[0])
                    _, _, out = run(tree, ["benchmarks/sim_speed.py", "--runs", "3"])
                    for label, factor in FACTOR.findall(out):
                        speed.setdefault((name, label.strip()), []).append(float(factor))
                    out = run(tree, ["-c", CPU_SPEED])[2]
                    speed.setdefault((name, "back to back, per CPU s"), []).append(float(out.split()[-1]))
        finally:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(before)], check=False)
    print(f"before = {args.rev}, after = working tree; {args.rounds} alternating rounds")
    b, a = statistics.median(help_wall["before"]), statistics.median(help_wall["after"])
    print(f"rig --help wall time      : before {b:.2f} s, after {a:.2f} s (after/before {a / b:.2f})")
    for label in sorted({label for _, label in speed}):
        b, a = statistics.median(speed[("before", label)]), statistics.median(speed[("after", label)])
        print(f"sim_speed {label:24s}: before {b:.0f}x, after {a:.0f}x real time (after/before {a / b:.3f})")


if __name__ == "__main__":
    main()
