"""Wall time of the full plans on the simulated stage, as a test engineer runs them:
`rig run fig11 --controller smc,smc-ft` (both axes, 5684 targets each) and
`rig run random --controller pid,smc-ft` (1000 targets each). Goals: <= 120 s and <= 60 s.

    python benchmarks/plans.py [--only fig11,random] [--max-multiple K] [--count N]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOALS_S = {"fig11": 120.0, "random": 60.0}


def run_plan(plan: str, controllers: str, extra: list[str]) -> tuple[float, dict]:
    out = Path(tempfile.mkdtemp(prefix=f"bench-{plan}-"))
    cmd = [sys.executable, "-m", "rig.cli", "run", plan, "--controller", controllers, "--out", str(out), "--rerun", "save", *extra]
    start = time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    if done.returncode not in (0, 1):
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return wall, json.loads((out / "summary.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="fig11,random")
    parser.add_argument("--max-multiple", type=int, default=250)
    parser.add_argument("--count", type=int, default=1000)
    args = parser.parse_args()
    jobs = {"fig11": ("smc,smc-ft", ["-o", f"max_multiple={args.max_multiple}"]),
            "random": ("pid,smc-ft", ["-o", f"count={args.count}"])}
    for plan in args.only.split(","):
        controllers, extra = jobs[plan]
        wall, summary = run_plan(plan, controllers, extra)
        goal = GOALS_S[plan] if (args.max_multiple, args.count) == (250, 1000) else None
        verdict = "" if goal is None else f" (goal <= {goal:.0f} s: {'met' if wall <= goal else 'MISSED'})"
        print(f"rig run {plan} --controller {controllers}: wall {wall:.1f} s{verdict}, "
              f"stage time {summary['stage_time_s']:.0f} s ({summary['stage_time_s'] / wall:.0f}x real time)")
        for controller, per_axis in summary["controllers"].items():
            for axis, s in per_axis.items():
                print(f"    {controller:6s} {axis}: n {s['n']}, mean {s['mean_um']:+.3f} um, std {s['std_um']:.3f} um, "
                      f"within +-2 um {s['pct_within_2um']:.2f} %, failures {len(s['failures'])}")


if __name__ == "__main__":
    main()
