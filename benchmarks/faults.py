"""The fault campaign of the CI/fault-suite issue, bigger than the tests run, as one table:
inputs tried, faults injected, runs survived, results lost.

    python benchmarks/faults.py [--fuzz-frames 50000] [--count 1000] [--quick]

(The fuzzers and checks are those of tests/test_faults.py and tests/test_rig_e2e.py.) Then the
hostile lab's campaign (benchmarks/hostile_campaign.py, injectors in rig/testing/hostile.py): another
node on the CAN bus, a glitching telemetry link, killed / frozen / interrupted processes,
careless command lines and run folders; one row per attack class: attacks tried, runs survived,
silent wrong results, hangs, tracebacks, results lost (the goal for the last four is 0).
`--quick` (~2 minutes idle) runs smaller fuzzers and a subset of each class.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import hostile_campaign
from drivers import StageClient
from plant_sim.bench.in_process import InProcessStage
from rig.testing import ENV, ROOT, run_rig
from rig.testing.faults import can_fuzz, estop_stopping_distance, telemetry_fuzz


def compare(a: pd.DataFrame, b: pd.DataFrame) -> tuple[int, int, float]:
    """Rows of b missing from a; rows whose stage behaviour differs (encoder position, settle
    time, fine-tune loops, pass); the largest difference of the reference reading (um).
    (Where the rows must be the same, same_bytes says so without a tolerance.)"""
    keys = ["controller", "axis", "index"]
    merged = b.merge(a, on=keys, how="left", suffixes=("", "_a"), indicator=True)
    missing = int((merged["_merge"] == "left_only").sum())
    both = merged[merged["_merge"] == "both"]
    differ = sum(int((both[c] != both[f"{c}_a"]).sum()) for c in ("encoder_mm", "settle_time_s", "fine_tune_loops", "pass"))
    return missing, differ, float((both["error_um"] - both["error_um_a"]).abs().max())


def same_bytes(a: Path, b: Path) -> bool:
    """cmp: the two results.csv are byte for byte the same (no tolerance)."""
    return subprocess.run(["cmp", "-s", str(a / "results.csv"), str(b / "results.csv")], check=False).returncode == 0


def children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fuzz-frames", type=int, default=50_000)
    parser.add_argument("--telemetry-frames", type=int, default=20_000)
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--quick", action="store_true", help="a ~2-minute campaign: small fuzzers, fewer attacks")
    parser.add_argument("--details", type=Path, help="also write every attack's outcome to this CSV")
    args = parser.parse_args()
    if args.quick:
        args.fuzz_frames, args.telemetry_frames, args.count = 5000, 2000, 100
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="faults-"))

    r = can_fuzz(args.fuzz_frames)
    ok = r["alive"] and r["rejected"] == r["malformed_commands"] == r["nacks"] and r["moved_counts"] == {"X": 0, "Y": 0}
    rows.append(("CAN fuzz", f"{r['frames']} frames ({r['malformed_commands']} malformed commands, {r['foreign']} foreign)",
                 f"{r['nacks']} nacked, {r['rejected']} counted; moved {r['moved_counts']}; next move {r['landed_um']:+.2f} um",
                 "1/1" if ok else "0/1", 0))

    t = telemetry_fuzz(args.telemetry_frames)
    good = set(range(t["frames"])) - t["damaged"]
    bad_in = len(set(t["decoded"]["seq"].tolist()) - good)
    rows.append(("telemetry fuzz", f"{t['frames']} frames", f"{t['injected']}, {t['garbage_bytes']} garbage bytes; "
                 f"{bad_in} corrupted accepted, lost counted {t['counters'].frames_lost} of {len(t['damaged'])}",
                 "1/1" if bad_in == 0 and t["counters"].frames == len(good) else "0/1", 0))

    plan = ("random", "-o", f"count={args.count}", "--controller", "pid,smc-ft", "--seed", "0", "--rerun", "off")
    run_rig("run", *plan, "--out", str(tmp / "clean"))
    run_rig("run", *plan, "--out", str(tmp / "again"))
    same = same_bytes(tmp / "clean", tmp / "again")
    rows.append(("repeated run", f"full random plan twice, {args.count} targets x 2 controllers",
                 f"results.csv {'identical (cmp)' if same else 'DIFFERENT (cmp)'}", "1/1" if same else "0/1", 0))
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    try:
        run_rig("run", *plan, "--out", str(tmp / "loaded"))
    finally:
        for spinner in spinners:
            spinner.kill()
            spinner.wait()
    same = same_bytes(tmp / "clean", tmp / "loaded")
    rows.append(("busy host", f"the same with {len(spinners)} busy loops on the cores",
                 f"results.csv {'identical (cmp)' if same else 'DIFFERENT (cmp)'}", "1/1" if same else "0/1", 0))
    lossy = run_rig("run", *plan, "--out", str(tmp / "lossy"), "--plant-sim-arg=--drop-rate=0.01")
    clean_rows = pd.read_csv(tmp / "clean" / "results.csv")
    missing = compare(pd.read_csv(tmp / "lossy" / "results.csv"), clean_rows)[0]
    same = same_bytes(tmp / "clean", tmp / "lossy")
    rows.append(("lost CAN frames", f"full random plan, {len(clean_rows)} targets", f"1 % of frames dropped both ways; "
                 f"results.csv {'identical (cmp)' if same else 'DIFFERENT (cmp)'} to the run without loss",
                 "1/1" if lossy.returncode in (0, 1) and same else "0/1", missing))

    cut = tmp / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", *plan, "--out", str(cut)], env=ENV, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while not (cut / "results.csv").exists() or len((cut / "results.csv").read_text().splitlines()) < args.count // 2:
        time.sleep(0.05)
    killed = time.monotonic()
    for pid in children(proc.pid):  # the rig's plant-sim
        os.kill(pid, signal.SIGKILL)
    _, err = proc.communicate()
    exit_s = time.monotonic() - killed
    before = pd.read_csv(cut / "results.csv")
    run_rig("resume", str(cut), "--rerun", "off")
    missing = compare(pd.read_csv(cut / "results.csv"), clean_rows)[0]
    kept = compare(pd.read_csv(cut / "results.csv"), before)[0]
    same = same_bytes(tmp / "clean", cut)
    rows.append(("dead stage", f"plant-sim SIGKILLed after {len(before)} targets",
                 f"rig exited {proc.returncode} after {exit_s:.2f} s ({'says the stage died' if 'died' in err else 'no reason given'}); resumed: "
                 f"results.csv {'identical (cmp)' if same else 'DIFFERENT (cmp)'} to the uninterrupted run",
                 "1/1" if proc.returncode == 3 and exit_s < 5 and same else "0/1", missing + kept))

    with InProcessStage(channel="estop-campaign", seed=0) as sim:
        with StageClient.open(interface="virtual", channel="estop-campaign") as client:
            seconds, distance = estop_stopping_distance(sim, client)
    rows.append(("e-stop at 24 mm/s", "1 e-stop", f"still within 0.5 um after {seconds * 1e3:.1f} ms of stage time, "
                 f"{distance * 1e6:.1f} um past the e-stop", "1/1", 0))

    print("| test | inputs tried | faults injected / outcome | runs survived | results lost |")
    print("|---|---|---|---|---|")
    for name, inputs, faults, survived, lost in rows:
        print(f"| {name} | {inputs} | {faults} | {survived} | {lost} |", flush=True)
    hostile_table(args.quick, args.details)


def hostile_table(quick: bool, details: Path | None) -> None:
    outcomes = []
    for attacks in (hostile_campaign.bus_attacks, hostile_campaign.telemetry_attacks,
                    hostile_campaign.process_attacks, hostile_campaign.cli_attacks, hostile_campaign.files_attacks):
        outcomes += attacks(quick)
    table = pd.DataFrame([dataclasses.asdict(o) | {"survived": o.survived} for o in outcomes])
    if details:
        table.to_csv(details, index=False)
    print()
    print("| attack class | attacks tried | runs survived | silent wrong results | hangs | tracebacks | results lost "
          "| other exit code |")
    print("|---|---|---|---|---|---|---|---|")
    for cls, g in table.groupby("attack_class", sort=False):
        print(f"| {cls} | {len(g)} | {int(g['survived'].sum())} | {int(g['silent_wrong'].sum())} | {int(g['hang'].sum())} "
              f"| {int(g['traceback'].sum())} | {int(g['lost'].sum())} | {int(g['wrong_exit'].sum())} |")
    print()
    for o in outcomes:
        if not o.survived:
            print(f"FAILED [{o.attack_class}] {o.name}: exit {o.rc}, {o.note or ''} last line: {o.last_line!r}"
                  f"{' (hung)' if o.hang else ''}{' (traceback)' if o.traceback else ''}")


if __name__ == "__main__":
    main()
