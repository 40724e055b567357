"""The fault campaign of the CI/fault-suite issue, bigger than the tests run, as one table:
inputs tried, faults injected, runs survived, results lost.

    python benchmarks/faults.py [--fuzz-frames 50000] [--count 1000] [--quick]

(The fuzzers and checks are those of tests/test_faults.py and tests/test_rig_e2e.py.) Then the
hostile lab's campaign (benchmarks/hostile_campaign.py, injectors in rig/testing/hostile.py): another
node on the CAN bus, a glitching telemetry link, killed / frozen / interrupted processes,
careless command lines and run folders; and the second round's (below, in this file): the stepper
stage's seams, telemetry rates and a second stream on the port, slcan under stress (through
SlcanProxy, lockstep), campaigns (specs, schedulers, damaged Parquet folders), plugin plans that
misbehave (benchmarks/repro/hostile_plans: `pip install -e` it, or that class is skipped), and
report / compare / view inputs. One row per attack class: attacks tried, runs survived, silent
wrong results, hangs, tracebacks, results lost (the goal for the last four is 0).
`--quick` runs smaller fuzzers and a subset of each class (~2 minutes idle for the first round's,
about as long again for the second's).
"""

from __future__ import annotations

import argparse
import contextlib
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
from rig.testing import ENV, ROOT, hostile, run_rig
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
                    hostile_campaign.process_attacks, hostile_campaign.cli_attacks, hostile_campaign.files_attacks,
                    stepper_attacks, telemetry_rate_attacks, slcan_attacks, campaign_attacks, plugin_attacks,
                    results_attacks):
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


# --- the second round (breaker2): the stepper stage, telemetry rates, slcan under stress,
# campaigns, plugin plans, reports and compare. Each attack says what it expects. ----------

STEPPER = str(ROOT / "docs" / "station.stepper.toml")


def _spec(folder: Path, name: str, vary: str = '"friction.Fc" = { dist = "normal", mean = 1.34, std = 0.10, low = 0.9 }',
          units: int = 2) -> Path:
    """A small campaign spec (random, 5 targets, smc-ft) with one [vary] line."""
    path = folder / f"{name}.toml"
    path.write_text(f'seed = 7\nunits = {units}\ncontrollers = ["smc-ft"]\nrequired_yield = 1.0\nretries = 0\n'
                    f'[plans.random]\ncount = 5\n[vary]\n{vary}\n')
    return path


def stepper_attacks(quick: bool) -> list:
    tmp = hostile_campaign.tempdir()
    spec = _spec(tmp, "unit")
    p = ("random", "-o", "count=3", "--rerun", "off")
    cls = "stepper stage"
    res = [] if quick else [
        hostile_campaign._bad_usage("--controller smc on the stepper station", "run", *p, "--station", STEPPER,
                                    "--controller", "smc", "--out", str(tmp / "a"), cls=cls),
        hostile_campaign._bad_usage("smc gains on the stepper station", "run", *p, "--station", STEPPER, "-o", "smc.p1=1",
                                    "-o", "smc.p2=1", "-o", "smc.mu=1", "-o", "smc.d=1", "--out", str(tmp / "b"), cls=cls),
    ]
    res += [
        hostile_campaign._bad_usage("impulse (a DC-drive test) on the stepper station", "run", "impulse", "-o", "places=2",
                                    "--rerun", "off", "--station", STEPPER, "--out", str(tmp / "c"), cls=cls),
        hostile_campaign._bad_usage("--unit SPEC:1 (a DC unit) on the stepper station", "run", *p, "--unit", f"{spec}:1",
                                    "--station", STEPPER, "--out", str(tmp / "d"), cls=cls),
    ]
    if not quick:
        res.append(hostile_campaign._bad_usage("stepper station, --plant-sim-arg=--stage=dc", "run", *p, "--station",
                                               STEPPER, "--plant-sim-arg=--stage=dc", "--out", str(tmp / "e"),
                                               expect=(0, 1, 2), cls=cls))
        res.append(_user_sim("a plant-sim --stage stepper behind a DC station (plant_sim = true)", ["--stage", "stepper"],
                             ("random", "-o", "count=3", "--rerun", "off"), cls))
    return res


def _user_sim(label: str, sim_args: list[str], rig_args: tuple, cls: str, expect=(2,)) -> hostile.Outcome:
    """The rig on a plant-sim of our own (slcan, plant_sim = true) started with sim_args."""
    tmp = hostile.tempdir()
    with hostile.bench(0, *sim_args) as ep:
        st = hostile.station_file(tmp, ep["can"][0], ep["telemetry"])
        st.write_text("plant_sim = true\n" + st.read_text())
        done = run_rig("run", *rig_args, "--station", str(st), "--out", str(tmp / "run"), timeout_s=200)
    text = done.stdout + done.stderr
    o = hostile.Outcome(cls, label, done.returncode, hostile.last_line(text),
                        traceback="Traceback (most recent call last)" in text)
    if done.returncode not in expect:
        o.silent_wrong, o.wrong_exit = done.returncode in (0, 1), done.returncode not in (0, 1)
        o.note = f"exit {done.returncode}, expected {expect}"
    return o


def _drop_landing_frames():
    state = {"last": None}

    def change(frames):
        keep = []
        for tick in frames["tick"].tolist():
            keep.append(state["last"] is None or tick - state["last"] != 1)
            state["last"] = tick
        return frames[keep] if len(frames) else frames
    return change


def _shift_ticks(ticks: int):
    def change(frames):
        frames = frames.copy()
        frames["tick"] += ticks
        return frames
    return change


def _every_nth(n: int):
    state = {"i": 0}

    def change(frames):
        keep = [(state["i"] + k) % n == 0 for k in range(len(frames))]
        state["i"] += len(frames)
        return frames[keep] if len(frames) else frames
    return change


def telemetry_rate_attacks(quick: bool) -> list:
    attacks = [
        ("a twin of every frame (same seq and tick), reference +10 um", hostile.twin_frames(10e-6)),
        ("a second stream on the port (own seq, ticks +245), reference +10 um",
         hostile.twin_frames(10e-6, seq_offset=7_000_000, tick_offset=245)),
        ("every frame's tick +15000 (1.5 s ahead of the stage's clock)", _shift_ticks(15000)),
        ("every landing frame (one tick apart) dropped, the overview kept", _drop_landing_frames()),
        ("every frame's tick -15000 (1.5 s behind)", _shift_ticks(-15000)),
        ("the stream at a third of its rate", _every_nth(3)),
    ]
    if quick:
        attacks = attacks[:3]
    clean = hostile_campaign.clean_run()
    res = []
    for name, change in attacks:
        o = hostile_campaign._telemetry_attack(name, clean, hostile.frame_mangle(change))
        o.attack_class = "telemetry rates and streams"
        res.append(o)
    return res


def _lockstep_station(folder: Path, can_port: str, telemetry_port: str) -> Path:
    st = hostile.station_file(folder, can_port, telemetry_port)
    st.write_text("plant_sim = true\n" + st.read_text())
    return st


def _slcan_attack(name: str, clean: pd.DataFrame, setup) -> hostile.Outcome:
    """The plan through an SlcanProxy (lockstep: plant_sim = true); after 5 targets setup(proxy,
    endpoints) changes the link and returns what undoes it."""
    tmp = hostile.tempdir()
    with hostile.bench() as ep:
        proxy = hostile.SlcanProxy(ep["can"][0])
        undo = None
        try:
            out = tmp / "run"
            proc = hostile.start_rig("run", *hostile.PLAN, "-o", f"count={hostile_campaign.COUNT}", "--station",
                                     str(_lockstep_station(tmp, proxy.port, ep["telemetry"])), "--out", str(out))
            hostile.wait_rows(out, 5, proc)
            before = hostile.rows_written(out)
            undo = setup(proxy, ep)
            rc, text, hung = hostile.finish(proc)
        finally:
            if undo:
                undo()
            proxy.close()
    return hostile.judge("slcan transport", name, out, clean, rc, text, hung, before, hostile_campaign.NOTICED)


def _slow(proxy, ep):
    proxy.write = hostile.dribble(3, 0.0005)


def _junk(direction: str):
    import random

    rng = random.Random(4)
    junk = [b"\x07", b"zzz\r", b"t12", b"\r", b"T1FFFFFFF8\r", b"t7FF0\r", b"hello\r"]

    def setup(proxy, ep):
        setattr(proxy, direction, lambda d: d + rng.choice(junk) if rng.random() < 0.3 else d)
    return setup


def _flood(ids: list[int]):
    import threading

    import can

    def setup(proxy, ep):
        bus = can.Bus(interface="slcan", channel=ep["can"][1], sleep_after_open=0)
        running = [True]

        def loop():
            i = 0
            while running[0]:
                with contextlib.suppress(can.CanError):
                    bus.send(can.Message(arbitration_id=ids[i % len(ids)], data=bytes([i & 0xFF]) * 8,
                                         is_extended_id=False))
                i += 1
        thread = threading.Thread(target=loop, daemon=True)
        thread.start()

        def undo():
            running[0] = False
            thread.join(2)
            bus.shutdown()
        return undo
    return setup


def slcan_attacks(quick: bool) -> list:
    attacks = [("the link in 1-3 byte pieces, 0.5 ms apart, both ways", _slow),
               ("garbage and cut frames between frames, to the stage", _junk("to_stage")),
               ("garbage and cut frames between frames, to the rig", _junk("to_rig")),
               ("a second slcan node floods ID 0x500 at full rate", _flood([0x500]))]
    if quick:
        attacks = attacks[:1]
    tmp = hostile.tempdir()
    with hostile.bench() as ep:
        done = run_rig("run", *hostile.PLAN, "-o", f"count={hostile_campaign.COUNT}", "--station",
                       str(_lockstep_station(tmp, ep["can"][0], ep["telemetry"])), "--out", str(tmp / "run"))
    assert done.returncode in (0, 1), done.stderr
    clean = pd.read_csv(tmp / "run" / "results.csv")
    return [_slcan_attack(name, clean, setup) for name, setup in attacks]


def campaign_attacks(quick: bool) -> list:
    tmp = hostile.tempdir()
    cls = "campaigns"
    base = _spec(tmp, "base")
    good = run_rig("campaign", str(base), "--workers", "1", "--out", str(tmp / "base"))
    assert good.returncode in (0, 1), good.stderr
    res = [] if quick else [
        hostile_campaign._bad_usage("normal with std < 0", "campaign", str(_spec(tmp, "std", '"friction.Fc" = '
                                    '{ dist = "normal", mean = 1.3, std = -1 }')), "--out", str(tmp / "a"), cls=cls),
        hostile_campaign._bad_usage("--unit SPEC:5 of a 2-unit campaign", "run", "random", "--unit", f"{base}:5",
                                    "--rerun", "off", "--out", str(tmp / "b"), cls=cls),
        hostile_campaign._bad_usage("--out a folder of another campaign", "campaign",
                                    str(_spec(tmp, "other", '"motor.R" = { dist = "tolerance", pct = 5 }')),
                                    "--workers", "1", "--out", str(tmp / "base"), cls=cls),
    ]
    res += [
        hostile_campaign._bad_usage("--scheduler nonsense (no tcp://HOST:PORT)", "campaign", str(base), "--scheduler",
                                    "nonsense", "--out", str(tmp / "c"), cls=cls),
    ]
    corrupt = tmp / "corrupt"
    subprocess.run(["cp", "-r", str(tmp / "base"), str(corrupt)], check=True)
    next(corrupt.glob("summary/*/*/unit-00000.parquet")).write_bytes(os.urandom(100))
    res.append(hostile_campaign._bad_usage("continued with a corrupt summary Parquet file", "campaign", str(base),
                                           "--workers", "1", "--out", str(corrupt), cls=cls))
    cut = tmp / "cut"
    subprocess.run(["cp", "-r", str(tmp / "base"), str(cut)], check=True)
    target = next(cut.glob("targets/*/*/unit-00001.parquet"))
    target.write_bytes(target.read_bytes()[: target.stat().st_size // 2])
    o = hostile_campaign._bad_usage("continued with a targets Parquet file cut in half", "campaign", str(base),
                                    "--workers", "1", "--out", str(cut), expect=(0, 1, 2), cls=cls)
    try:  # a verdict is fine if the task was run again; not if the dataset it reports on cannot be read
        pd.read_parquet(cut / "targets")
    except Exception:  # noqa: BLE001 - pyarrow raises several kinds
        if o.rc in (0, 1):
            o.silent_wrong, o.note = True, "verdict given; targets dataset left unreadable"
    res.append(o)
    if not quick:
        res.append(hostile_campaign._bad_usage("--scheduler with no scheduler there", "campaign", str(base),
                                               "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp / "d"),
                                               expect=(2, 3), cls=cls))
        res.append(hostile_campaign._bad_usage("units = 10^12", "campaign", str(_spec(tmp, "huge", units=10**12)),
                                               "--workers", "1", "--out", str(tmp / "e"), cls=cls, timeout=hostile.HANG_S))
        res.append(hostile_campaign._bad_usage("motor.J = 0 (a unit with no mass)", "campaign",
                                               str(_spec(tmp, "massless", '"motor.J" = [0.0]')), "--workers", "1",
                                               "--out", str(tmp / "f"), expect=(2, 3), cls=cls))
    return res


def plugin_attacks(quick: bool) -> list:
    """Plans that misbehave: benchmarks/repro/hostile_plans (pip install -e it first)."""
    from importlib.metadata import entry_points

    cls = "plugin plans"
    if "hostile-raises" not in {e.name for e in entry_points(group="stagerig.plans")}:
        print("plugin plans skipped: pip install -e benchmarks/repro/hostile_plans", file=sys.stderr)
        return []
    tmp = hostile.tempdir()

    def plan(label: str, name: str, expect=(2, 3)):
        return hostile_campaign._bad_usage(label, "run", name, "--rerun", "off", "--out", str(tmp / name),
                                           expect=expect, cls=cls, timeout=hostile.HANG_S * 2)
    res = [plan("run() raises", "hostile-raises"), plan("run() calls sys.exit(0)", "hostile-exit")]
    if quick:
        return res
    res += [plan("an option whose default is outside its range", "hostile-bad-option", expect=(2,)),
            plan("a measurement that is a string", "hostile-garbage")]
    bad_row = plan("ctx.record_target of a row with no plan/controller/index", "hostile-bad-row")
    after = run_rig("resume", str(tmp / "hostile-bad-row"), "--rerun", "off")
    if after.returncode == 2:  # the folder cannot be continued: its good row is stranded
        bad_row.lost, bad_row.note = 1, (bad_row.note + " then rig resume exit 2 (the folder cannot be trusted)").strip()
    res.append(bad_row)
    res += [plan("an option named like a common one (telemetry_divider)", "hostile-clash-option", expect=(2,)),
            plan("a NaN measurement", "hostile-nan", expect=(1,)),
            plan("no measurements at all", "hostile-no-limits", expect=(1,))]
    return res


def results_attacks(quick: bool) -> list:
    tmp = hostile.tempdir()
    cls = "report, compare, view"
    p = ("random", "-o", "count=4", "--rerun", "off")
    for name, extra in (("a", ("--rerun", "save")), ("b", ("--seed", "3")), ("tol", ("-o", "tolerance_um=0.5")))[: 2 if quick else 3]:
        done = run_rig("run", *p, *extra, "--out", str(tmp / name))  # "a" with its recording (the last --rerun wins)
        assert done.returncode in (0, 1), done.stderr
    a, b = str(tmp / "a"), str(tmp / "b")
    res = [
        hostile_campaign._bad_usage("rig run --junit DIR (a directory)", "run", *p, "--out", str(tmp / "c"), "--junit",
                                    str(tmp), cls=cls),
        hostile_campaign._bad_usage("rig compare --alpha nan", "compare", a, b, "--alpha", "nan", cls=cls),
    ]
    if not quick:
        res.append(hostile_campaign._bad_usage("rig compare --alpha 2", "compare", a, b, "--alpha", "2", cls=cls))
        res.append(hostile_campaign._bad_usage("rig compare of two tolerances", "compare", a, str(tmp / "tol"), cls=cls))
        res.append(hostile_campaign._bad_usage("rig view --web --port 99999", "view", str(tmp / "a"), "--web", "--port",
                                               "99999", cls=cls, timeout=30))
    return res


if __name__ == "__main__":
    main()
