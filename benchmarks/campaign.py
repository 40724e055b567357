"""Campaign throughput: simulated stage-seconds per wall second on an embedded Dask cluster
of 1 worker, then of 2 (one per core here), the scaling between them, and from it, on
paper, the wall time of 1000 units x full fig11 x smc-ft on a 64-core cluster.

    .venv/bin/python benchmarks/campaign.py [--tasks-per-worker 2] [--max-multiple 2]

Each run is a fresh campaign of `tasks-per-worker` x workers units (fig11, smc-ft, max_multiple K);
the wall time runs from the first submit to the last file written (the cluster is started
and its kernels warmed before). One full fig11 task (K = 250) is timed on 1 worker for the
estimate. Other load on the machine lowers every figure: say so when quoting them.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

from rig import campaign
from rig.campaign import CampaignSpec

FULL_UNITS, FULL_CORES = 1000, 64


def spec(units: int, max_multiple: int, seed: int = 5) -> CampaignSpec:
    return CampaignSpec.from_dict({
        "seed": seed, "units": units, "controllers": ["smc-ft"], "plans": {"fig11": {"max_multiple": max_multiple}},
        "vary": {"friction.Fc": {"dist": "normal", "mean": 1.34, "std": 0.08}, "motor.R": {"dist": "tolerance", "pct": 5}},
    }, source="benchmark")


def timed(client, the_spec: CampaignSpec, root: Path) -> tuple[float, float, float]:
    """(stage seconds simulated, wall seconds, the tasks' CPU seconds) of one campaign on `client`."""
    client.register_plugin(campaign.WarmKernels())  # before the clock starts
    out = Path(tempfile.mkdtemp(dir=root))
    started = time.perf_counter()
    summary = campaign.execute(the_spec, out, client)
    wall = time.perf_counter() - started
    return float(summary["stage_time_s"].sum()), wall, float(summary["cpu_time_s"].sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks-per-worker", type=int, default=2)
    parser.add_argument("--max-multiple", type=int, default=2)
    parser.add_argument("--no-full", action="store_true", help="skip the full fig11 task (and the estimate)")
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    print(f"machine: {cores} cores, load average {os.getloadavg()[0]:.1f} at start")
    throughput, per_cpu = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for workers in (1, 2):
            client = campaign.open_client(workers=workers)
            try:
                stage_s, wall, cpu = timed(client, spec(args.tasks_per_worker * workers, args.max_multiple), root)
                throughput[workers], per_cpu[workers] = stage_s / wall, stage_s / cpu
                print(f"{workers} worker(s): {args.tasks_per_worker * workers} tasks of fig11 K={args.max_multiple}: "
                      f"{stage_s:.0f} stage-s in {wall:.1f} s wall = {throughput[workers]:.0f} stage-s per wall s "
                      f"({per_cpu[workers]:.0f} per CPU-s of the workers; load average now {os.getloadavg()[0]:.1f})")
                if workers == 1 and not args.no_full:
                    full_stage, full_wall, full_cpu = timed(client, spec(1, 250, seed=6), root)
            finally:
                campaign.close_client(client)
    scaling = throughput[2] / throughput[1]
    print(f"scaling 1 -> 2 workers: {scaling:.2f}x (goal >= 1.8x)")
    if args.no_full:
        return
    rounds = math.ceil(FULL_UNITS / FULL_CORES)
    print(f"one unit of full fig11 (5684 targets, X and Y) with smc-ft: {full_stage:.0f} stage-s, "
          f"{full_wall:.1f} s wall, {full_cpu:.1f} CPU-s on 1 worker")
    for what, rate in (("as measured here, both cores busy", throughput[2] / 2),
                       ("a core to itself (CPU time)", full_stage / full_cpu)):
        task_wall = full_stage / rate
        print(f"on paper, {FULL_UNITS} units x full fig11 x smc-ft on {FULL_CORES} cores, 1 worker per core at "
              f"{rate:.0f} stage-s/s ({what}): {rounds} rounds x {task_wall:.1f} s = {rounds * task_wall / 60:.1f} min "
              f"({FULL_UNITS * full_stage / 3600:.0f} stage-hours)")


if __name__ == "__main__":
    main()
