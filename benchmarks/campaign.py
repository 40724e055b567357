"""Campaign throughput: simulated stage-seconds per wall second on an embedded Dask cluster
of 1 worker and of 2 (one per core here), the scaling between them, and from it, on
paper, the wall time of 1000 units x full fig11 x smc-ft on a 64-core cluster.

    .venv/bin/python benchmarks/campaign.py [--rounds 3] [--tasks-per-worker 2] [--max-multiple 2] [--no-full]

Each measurement is a fresh campaign of `tasks-per-worker` x workers units (fig11, smc-ft,
max_multiple K) on a cluster started, and its workers warmed, before the clock starts;
the wall time runs from the first submit to the last file written. The 1- and 2-worker
measurements alternate for `rounds` rounds, so load that comes and goes on a shared
machine falls on both alike; the scaling is that of the medians. Besides the throughput,
each line says where the wall time went:

- occupancy: the share of the workers' wall time spent inside a task (the rest is Dask:
  scheduling, transfer, the gap between one task and the next, the tail);
- CPU share: the share of their cores the workers' tasks got from the OS (below 100 %,
  other processes ran on those cores: the client, other jobs);
- the CPU seconds the worker processes spent outside tasks, and the client's (which
  holds the scheduler of an embedded cluster, and writes the files).

One full fig11 task (K = 250) is timed on 1 worker for the estimate.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from rig import campaign
from rig.campaign import CampaignSpec

FULL_UNITS, FULL_CORES = 1000, 64


def spec(units: int, max_multiple: int, seed: int) -> CampaignSpec:
    return CampaignSpec.from_dict({
        "seed": seed, "units": units, "controllers": ["smc-ft"], "plans": {"fig11": {"max_multiple": max_multiple}},
        "vary": {"friction.Fc": {"dist": "normal", "mean": 1.34, "std": 0.08}, "motor.R": {"dist": "tolerance", "pct": 5}},
    }, source="benchmark")


@dataclass
class Measured:
    workers: int
    tasks: int
    stage_s: float
    wall_s: float
    task_wall_s: float  # summed over tasks
    task_cpu_s: float
    worker_cpu_s: float  # the worker processes' CPU over the run, tasks included
    client_cpu_s: float  # this process: the client and the embedded scheduler

    @property
    def throughput(self) -> float:
        return self.stage_s / self.wall_s

    def line(self) -> str:
        return (f"{self.workers} worker(s), {self.tasks} tasks: {self.stage_s:.0f} stage-s in {self.wall_s:.1f} s wall = "
                f"{self.throughput:.0f} stage-s/s ({self.stage_s / self.task_cpu_s:.0f} per task CPU-s); occupancy "
                f"{self.task_wall_s / (self.workers * self.wall_s):.1%}, CPU share {self.task_cpu_s / self.task_wall_s:.1%}; "
                f"outside tasks: workers {self.worker_cpu_s - self.task_cpu_s:.2f} CPU-s, client {self.client_cpu_s:.2f} CPU-s; "
                f"load {os.getloadavg()[0]:.1f}")


def _cpu() -> float:
    return time.process_time()


def _client_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def idle_cost(client, seconds: float = 3.0) -> tuple[float, float]:
    """CPU (share of a core) the client with its scheduler, and the workers together, use while no task runs."""
    workers, mine, started = client.run(_cpu), _client_cpu(), time.perf_counter()
    time.sleep(seconds)
    after = client.run(_cpu)
    wall = time.perf_counter() - started
    return (_client_cpu() - mine) / wall, sum(after[w] - workers[w] for w in workers) / wall


def timed(workers: int, the_spec: CampaignSpec, root: Path, idle: bool = False) -> Measured:
    client = campaign.open_client(workers=workers)
    try:
        client.register_plugin(campaign.WarmWorker())  # before the clock starts
        if idle:
            mine, theirs = idle_cost(client)
            print(f"an idle embedded cluster of {workers} workers: client and scheduler {mine:.1%} of a core, "
                  f"workers {theirs:.1%} (nannies not counted)")
        out = Path(tempfile.mkdtemp(dir=root))
        worker_cpu = client.run(_cpu)
        client_cpu = _client_cpu()
        started = time.perf_counter()
        summary = campaign.execute(the_spec, out, client)
        wall = time.perf_counter() - started
        client_cpu = _client_cpu() - client_cpu
        worker_after = client.run(_cpu)
    finally:
        campaign.close_client(client)
    return Measured(workers, len(summary), float(summary["stage_time_s"].sum()), wall,
                    float(summary["wall_time_s"].sum()), float(summary["cpu_time_s"].sum()),
                    sum(worker_after[w] - worker_cpu[w] for w in worker_cpu), client_cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--tasks-per-worker", type=int, default=2)
    parser.add_argument("--max-multiple", type=int, default=2)
    parser.add_argument("--no-full", action="store_true", help="skip the full fig11 task (and the estimate)")
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    print(f"machine: {cores} cores, load average {os.getloadavg()[0]:.1f} at start")
    runs: dict[int, list[Measured]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for r in range(args.rounds):
            for workers in (1, 2):
                n = args.tasks_per_worker * workers
                runs[workers].append(timed(workers, spec(n, args.max_multiple, seed=100 * r + workers), root,
                                           idle=r == 0 and workers == 2))
                print(f"round {r + 1}: {runs[workers][-1].line()}", flush=True)
        if not args.no_full:
            full = timed(1, spec(1, 250, seed=6), root)
    median = {w: statistics.median(m.throughput for m in runs[w]) for w in runs}
    print(f"median throughput: 1 worker {median[1]:.0f}, 2 workers {median[2]:.0f} stage-s/s; "
          f"scaling 1 -> 2 workers: {median[2] / median[1]:.2f}x (goal >= 1.8x)")
    # what Dask and the tasks make of the cores, whatever else runs on them: the throughput the
    # workers would have had with their cores to themselves (occupancy x stage-s per task CPU-s)
    alone = {w: statistics.median(w * m.task_wall_s / (w * m.wall_s) * m.stage_s / m.task_cpu_s for m in runs[w])
             for w in runs}
    print(f"with the cores to the workers alone (occupancy x stage-s per task CPU-s, the same runs): 1 worker "
          f"{alone[1]:.0f}, 2 workers {alone[2]:.0f} stage-s/s, scaling {alone[2] / alone[1]:.2f}x")
    if args.no_full:
        return
    rounds = math.ceil(FULL_UNITS / FULL_CORES)
    print(f"one unit of full fig11 (5684 targets, X and Y) with smc-ft: {full.stage_s:.0f} stage-s, "
          f"{full.wall_s:.1f} s wall, {full.task_cpu_s:.1f} CPU-s on 1 worker")
    for what, rate in (("as measured here with 2 workers, per worker", median[2] / 2),
                       ("a core to itself (the task's CPU time)", full.stage_s / full.task_cpu_s)):
        task_wall = full.stage_s / rate
        print(f"on paper, {FULL_UNITS} units x full fig11 x smc-ft on {FULL_CORES} cores, 1 worker per core at "
              f"{rate:.0f} stage-s/s ({what}): {rounds} rounds x {task_wall:.1f} s = {rounds * task_wall / 60:.1f} min "
              f"({FULL_UNITS * full.stage_s / 3600:.0f} stage-hours)")


if __name__ == "__main__":
    main()
