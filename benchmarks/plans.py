"""Wall time of the full plans on the simulated stage, as a test engineer runs them:
`rig run fig11 --controller smc,smc-ft` (both axes, 5684 targets each) and
`rig run random --controller pid,smc-ft` (1000 targets each), and of the same work on the
direct Stage API (no bus: what a campaign task runs), one after the other in this run.
Goals: rig run fig11 <= 30 s and its ratio to the direct API <= 1.25; random <= 60 s.
The rig runs its controllers side by side (`--jobs`, by default one per core, as the rig's own default).

    python benchmarks/plans.py [--only fig11,random] [--max-multiple K] [--count N] [--seed S] [--jobs N]
                               [--before REV [--runs N]] [--side-by-side]

The direct API runs each controller in turn on one core, with the rig's seed and options;
its rows are the rig's, bit for bit (the same lockstep grants: docs/campaign.md), which
this checks, so the two times are of the same work. Other load on the machine lowers
every figure: the load average is printed with them.

With --before REV, only the rig run of each plan, in REV's tree (a temporary git worktree,
its sources first on PYTHONPATH) and in this one, alternating --runs times so the machine's
load falls on both alike: wall and CPU (the rig and its plant-sims) medians, after/before,
and whether the two trees' results.csv are the same bytes.

With --side-by-side, only where the rig's wall time goes when its controllers share the
machine: each controller alone (one rig run each, one after the other), both in one rig run
(`--jobs 2`: a thread and a plant-sim each), and two rig runs of one controller each at once
(a process each), with the speed-up of each over running them one after the other.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

GOALS_S = {"fig11": 30.0, "random": 60.0}
GOAL_RATIO = 1.25
SAME = ["axis", "index", "target_mm", "encoder_mm", "reference_mm", "error_um", "settle_time_s", "fine_tune_loops", "tick"]


HERE = Path(__file__).resolve().parents[1]


def run_plan(plan: str, controllers: str, extra: list[str], seed: int, jobs: int,
             tree: Path | None = None) -> tuple[float, Path, float]:
    """The rig run (in `tree`'s sources if given): wall time, its folder, CPU seconds of it and its children."""
    out = Path(tempfile.mkdtemp(prefix=f"bench-{plan}-"))
    cmd = [sys.executable, "-m", "rig.cli", "run", plan, "--controller", controllers, "--seed", str(seed),
           "--out", str(out), "--rerun", "save", "--jobs", str(jobs), *extra]
    env = None if tree is None else dict(os.environ, PYTHONPATH=str(tree))
    before, start = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=tree)
    wall, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, out, cpu


def before_after(rev: str, runs: int, work: dict, plans: list[str], seed: int, jobs: int | None) -> None:
    with tempfile.TemporaryDirectory(prefix="plans-before-") as tmp:
        old = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(old), rev], check=True)
        try:
            trees = {"before": old, "after": HERE}
            print(f"before = {rev}, after = this working tree; {runs} runs each, alternating")
            for plan in plans:
                controllers, extra = work[plan]
                n_jobs = jobs or min(len(controllers.split(",")), len(os.sched_getaffinity(0)))
                got: dict[str, list[tuple[float, float, bytes]]] = {name: [] for name in trees}
                for n in range(runs):
                    for name, tree in (trees.items() if n % 2 == 0 else reversed(trees.items())):
                        wall, out, cpu = run_plan(plan, controllers, extra, seed, n_jobs, tree)
                        got[name].append((wall, cpu, (out / "results.csv").read_bytes()))
                same = len({rows for runs_of in got.values() for *_, rows in runs_of}) == 1
                print(f"rig run {plan} --controller {controllers} --jobs {n_jobs}: results.csv "
                      f"{'the same bytes in every run of both trees' if same else 'DIFFERS'}; load average now "
                      f"{os.getloadavg()[0]:.1f}")
                for i, what in enumerate(("wall", "CPU")):
                    b, a = (statistics.median(r[i] for r in got[name]) for name in trees)
                    print(f"    {what:4s} median: before {b:6.1f} s ({', '.join(f'{r[i]:.1f}' for r in got['before'])}), "
                          f"after {a:6.1f} s ({', '.join(f'{r[i]:.1f}' for r in got['after'])}): after/before {a / b:.2f}")
        finally:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(old)], check=False)


def side_by_side(plan: str, controllers: str, extra: list[str], seed: int) -> None:
    names = controllers.split(",")
    alone = {c: run_plan(plan, c, extra, seed, 1)[0] for c in names}
    serial = sum(alone.values())
    threads, _, _ = run_plan(plan, controllers, extra, seed, len(names))
    start = time.perf_counter()
    with ThreadPoolExecutor(len(names)) as pool:
        list(pool.map(lambda c: run_plan(plan, c, extra, seed, 1), names))
    processes = time.perf_counter() - start
    print(f"rig run {plan}: each controller alone {', '.join(f'{c} {t:.1f} s' for c, t in alone.items())} "
          f"(one after the other {serial:.1f} s)")
    print(f"    side by side in one rig (--jobs {len(names)}, threads): {threads:.1f} s, speed-up {serial / threads:.2f}x")
    print(f"    side by side as {len(names)} rig processes: {processes:.1f} s, speed-up {serial / processes:.2f}x; "
          f"load average now {os.getloadavg()[0]:.1f}")


def run_direct(plan: str, controllers: str, options: dict, seed: int) -> tuple[float, dict]:
    """The same plan and controllers on the direct Stage API in this process, one after the other."""
    from rig import campaign

    campaign.WarmWorker().setup(None)  # as a campaign's worker: the kernels loaded before the clock starts
    start, rows = time.perf_counter(), {}
    for controller in controllers.split(","):
        rows[controller], _ = campaign.run_task(campaign.Task(plan, controller, 0), {"seed": seed}, options)
    return time.perf_counter() - start, rows


def same_rows(out: Path, direct: dict) -> bool:
    from rig.results import read_results

    bus = read_results(out)
    for controller, mine in direct.items():
        theirs = bus[bus["controller"] == controller].sort_values(["axis", "index"]).reset_index(drop=True)
        mine = mine.sort_values(["axis", "index"]).reset_index(drop=True)
        if len(theirs) != len(mine):
            return False
        for column in SAME:
            a, b = theirs[column].to_numpy(), mine[column].to_numpy()
            if b.dtype.kind == "f":
                b = np.array([round(v, 6) for v in b.tolist()])  # as results.csv holds them (not numpy's rounding)
            if not np.array_equal(a, b):
                return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="fig11,random")
    parser.add_argument("--max-multiple", type=int, default=250)
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=None, help="controllers the rig runs side by side (default: one per core)")
    parser.add_argument("--before", metavar="REV", help="only the rig runs, in this git revision's tree and this one, alternating")
    parser.add_argument("--runs", type=int, default=2, help="with --before: runs of each tree")
    parser.add_argument("--side-by-side", action="store_true",
                        help="only: each controller alone, both in one rig, both as two rig processes")
    args = parser.parse_args()
    from rig.runner import plan_options

    work = {"fig11": ("smc,smc-ft", {"max_multiple": args.max_multiple}),
            "random": ("pid,smc-ft", {"count": args.count})}
    print(f"machine: {len(os.sched_getaffinity(0))} cores, load average {os.getloadavg()[0]:.1f} at start")
    if args.side_by_side:
        for plan in args.only.split(","):
            controllers, options = work[plan]
            side_by_side(plan, controllers, [a for k, v in options.items() for a in ("-o", f"{k}={v}")], args.seed)
        return
    if args.before:
        flags = {plan: (controllers, [a for k, v in options.items() for a in ("-o", f"{k}={v}")])
                 for plan, (controllers, options) in work.items()}
        before_after(args.before, args.runs, flags, args.only.split(","), args.seed, args.jobs)
        return
    for plan in args.only.split(","):
        controllers, options = work[plan]
        extra = [a for k, v in options.items() for a in ("-o", f"{k}={v}")]
        jobs = args.jobs or min(len(controllers.split(",")), len(os.sched_getaffinity(0)))
        wall, out, _ = run_plan(plan, controllers, extra, args.seed, jobs)
        direct_wall, direct_rows = run_direct(plan, controllers, plan_options(plan, options), args.seed)
        summary = json.loads((out / "summary.json").read_text())
        full = (args.max_multiple, args.count) == (250, 1000)
        goal = f"{'met' if wall <= GOALS_S[plan] else 'MISSED'}" if full else "n/a: not the full plan"
        ratio = wall / direct_wall
        print(f"rig run {plan} --controller {controllers} --jobs {jobs}: wall {wall:.1f} s (goal <= {GOALS_S[plan]:.0f} s: "
              f"{goal}), stage time {summary['stage_time_s']:.0f} s ({summary['stage_time_s'] / wall:.0f}x real time)")
        print(f"    the same on the direct API: {direct_wall:.1f} s; rig / direct = {ratio:.2f} (goal <= {GOAL_RATIO}: "
              f"{'met' if ratio <= GOAL_RATIO else 'MISSED'}); rows {'identical' if same_rows(out, direct_rows) else 'DIFFER'}; "
              f"load average now {os.getloadavg()[0]:.1f}")
        for controller, per_axis in summary["controllers"].items():
            for axis, s in per_axis.items():
                print(f"    {controller:6s} {axis}: n {s['n']}, mean {s['mean_um']:+.3f} um, std {s['std_um']:.3f} um, "
                      f"within +-2 um {s['pct_within_tol']:.2f} %, failures {len(s['failures'])}")


if __name__ == "__main__":
    main()
