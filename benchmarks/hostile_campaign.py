"""The hostile lab's attacks on `rig`, one function each, grouped by class; each returns
rig.testing.hostile.Outcome. benchmarks/faults.py runs them and prints the campaign table."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from drivers.protocol.telemetry import encode_frames
from rig.testing import ENV, ROOT, run_rig
from rig.testing.hostile import (
    PLAN,
    Intruder,
    Outcome,
    TelemetryTap,
    bench,
    finish,
    judge,
    last_line,
    rows_written,
    start_rig,
    station_file,
    tempdir,
    wait_rows,
)

COUNT = 30
NOTICED = ("another node", "foreign", "not trusted", "cannot be trusted", "telemetry", "intruder")


def clean_run() -> pd.DataFrame:
    """The rows of the plan on a fresh bench, nobody else on the bus."""
    tmp = tempdir()
    with bench() as ep:
        st = station_file(tmp, ep["can"][0], ep["telemetry"])
        done = run_rig("run", *PLAN, "-o", f"count={COUNT}", "--station", str(st), "--out", str(tmp / "run"))
    assert done.returncode in (0, 1), done.stderr
    return pd.read_csv(tmp / "run" / "results.csv")


def _bus_attack(name: str, clean: pd.DataFrame, act, after_rows: int = 5) -> Outcome:
    """Run the plan on a fresh bench; after `after_rows` targets, act(intruder) on the second port."""
    tmp = tempdir()
    with bench() as ep:
        st = station_file(tmp, ep["can"][0], ep["telemetry"])
        intruder = Intruder(ep["can"][1])
        try:
            out = tmp / "run"
            proc = start_rig("run", *PLAN, "-o", f"count={COUNT}", "--station", str(st), "--out", str(out))
            wait_rows(out, after_rows, proc)
            before = rows_written(out)
            act(intruder)
            rc, text, hung = finish(proc)
        finally:
            intruder.close()
    return judge("CAN bus: another node", name, out, clean, rc, text, hung, before, NOTICED)


def _forge_done(offset_m: float = 0.0, n: int = 3):
    def act(intruder: Intruder) -> None:
        left = [n]

        def on_move(f):
            if left[0] <= 0:
                return
            left[0] -= 1
            intruder.send("MOVE_DONE", axis=f["axis"], seq=f["seq"], fine_tune_loops=0, stopped=0, aborted=0,
                          position=f["target"] + offset_m)
            intruder.send("MOVE_DONE_TIME", seq_low=f["seq"] & 0xFF, settle_ticks=300,
                          tick=(intruder.last_tick + 300) & 0xFFFFFFFF)
        intruder.on_move = on_move
        time.sleep(3)
    return act


def _forge_ack(intruder: Intruder) -> None:
    intruder.on_move = lambda f: intruder.send("ACK", command=0x20, seq=f["seq"], code=0, axis=f["axis"])
    time.sleep(3)


def _command(name: str, times: int = 1, gap: float = 0.2, **signals):
    def act(intruder: Intruder) -> None:
        for _ in range(times):
            intruder.send(name, seq=random.randrange(1 << 16), **signals)
            time.sleep(gap)
    return act


def _stop_on_move(n: int = 3):
    """STOP (all axes) the moment the rig's next MOVE is seen on the bus, n times: a move cut short."""
    def act(intruder: Intruder) -> None:
        left = [n]

        def on_move(f):
            if left[0] > 0:
                left[0] -= 1
                intruder.send("STOP", axis=255, seq=random.randrange(1 << 16))
        intruder.on_move = on_move
        time.sleep(3)
    return act


def _forge(name: str, times: int = 3, **signals):
    def act(intruder: Intruder) -> None:
        for _ in range(times):
            fields = {k: (v(intruder) if callable(v) else v) for k, v in signals.items()}
            intruder.send(name, **fields)
            time.sleep(0.1)
    return act


def bus_attacks(quick: bool) -> list:
    def tick(intruder: Intruder) -> int:
        return (intruder.last_tick + 50) & 0xFFFFFFFF

    attacks = [
        ("forged MOVE_DONE at the target, plausible seq and clock", _forge_done()),
        ("forged MOVE_DONE 5 um off target", _forge_done(5e-6)),
        ("a second ACK for every MOVE", _forge_ack),
        ("another host: STOP all axes as the rig's MOVE goes out (x3)", _stop_on_move()),
        ("another host: ESTOP", _command("ESTOP")),
        ("another host: SET_ZERO X (x5)", _command("SET_ZERO", times=5, axis=0)),
        ("another host: MOVE X to +5 mm (x8)", _command("MOVE", times=8, gap=0.05, axis=0, target=5e-3)),
        ("another host: CLEAR X (x8)", _command("CLEAR", times=8, gap=0.05, axis=0)),
        ("forged PONG with a wild clock", _forge("PONG", seq=lambda i: random.randrange(1 << 16), tick=1 << 46)),
        ("forged FAULT X (stall)", _forge("FAULT", axis=0, faults=2, state=4, tick=tick)),
        ("forged STATUS X idle at 0", _forge("STATUS", axis=0, state=0, faults=0, cycle=7, position=0.0)),
    ]
    if quick:
        attacks = [attacks[i] for i in (0, 3, 4, 5, 6)]
    clean = clean_run()
    return [_bus_attack(name, clean, act) for name, act in attacks]


# --- telemetry ----------------------------------------------------------------------------

def _telemetry_attack(name: str, clean: pd.DataFrame, mangle_factory, after_rows: int = 5) -> Outcome:
    tmp = tempdir()
    with bench() as ep:
        tap = TelemetryTap(ep["telemetry"])
        try:
            st = station_file(tmp, ep["can"][0], tap.port)
            out = tmp / "run"
            proc = start_rig("run", *PLAN, "-o", f"count={COUNT}", "--station", str(st), "--out", str(out))
            wait_rows(out, after_rows, proc)
            before = rows_written(out)
            tap.mangle = mangle_factory()
            rc, text, hung = finish(proc)
        finally:
            tap.close()
    return judge("telemetry link", name, out, clean, rc, text, hung, before, NOTICED)


def _drop_bytes():
    rng = np.random.default_rng(4)
    return lambda d: bytes(b for b in d if rng.random() > 0.01)


def _garbage():
    rng = np.random.default_rng(5)
    return lambda d: d + bytes(rng.integers(0, 256, 40, dtype=np.uint8)) if rng.random() < 0.2 else d


def _freeze():
    return lambda d: b""


def _wild_tick():
    cols = {"tick": np.array([1 << 40])}
    for axis in ("X", "Y"):
        cols |= {f"{axis}.target": np.zeros(1), f"{axis}.profile": np.zeros(1), f"{axis}.reference": np.zeros(1),
                 f"{axis}.encoder": np.zeros(1, np.int64), f"{axis}.voltage": np.zeros(1, np.float32),
                 f"{axis}.sigma": np.zeros(1, np.float32), f"{axis}.state": np.zeros(1, np.uint8)}
    frame = encode_frames(cols, first_seq=123456)
    state = {"n": 0}

    def mangle(d: bytes) -> bytes:
        state["n"] += 1
        return d + frame if state["n"] % 10 == 0 else d
    return mangle


def telemetry_attacks(quick: bool) -> list:
    attacks = [("1 % of bytes lost", _drop_bytes), ("garbage bursts", _garbage),
               ("a valid frame with a wild tick, every 10th read", _wild_tick), ("frozen stream", _freeze)]
    if quick:
        attacks = [attacks[i] for i in (0, 3)]
    clean = clean_run()
    return [_telemetry_attack(name, clean, f) for name, f in attacks]


# --- processes ----------------------------------------------------------------------------

def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True, check=False).stdout
    return [int(p) for p in out.split()]


def process_attacks(quick: bool) -> list:
    res = []
    plan = (*PLAN, "-o", f"count={COUNT}")

    # plant-sim frozen (SIGSTOP) mid-run for 15 s, then let go
    tmp = tempdir()
    out = tmp / "run"
    proc = start_rig("run", *plan, "--out", str(out))
    wait_rows(out, 5, proc)
    before = rows_written(out)
    sims = _children(proc.pid)
    for p in sims:
        os.kill(p, signal.SIGSTOP)
    time.sleep(15)
    for p in sims:
        with_suppress(os.kill, p, signal.SIGCONT)
    rc, text, hung = finish(proc)
    res.append(judge("processes and signals", "plant-sim SIGSTOPped 15 s mid-run", out, None, rc, text, hung, before))

    # the rig SIGKILLed mid-run, then resumed
    tmp = tempdir()
    out = tmp / "run"
    proc = start_rig("run", *plan, "--out", str(out))
    wait_rows(out, 10, proc)
    proc.kill()
    proc.communicate()
    before_df = pd.read_csv(out / "results.csv")
    done = run_rig("resume", str(out), "--rerun", "off")
    o = judge("processes and signals", "rig SIGKILLed mid-run, then `rig resume`", out, None, done.returncode,
              done.stdout + done.stderr, False, len(before_df))
    after = pd.read_csv(out / "results.csv")
    kept = before_df.merge(after, on=list(before_df.columns), how="left", indicator=True)
    o.lost = int((kept["_merge"] == "left_only").sum())
    if done.returncode not in (0, 1) or len(after) != COUNT:
        o.note += f" resume exit {done.returncode}, {len(after)} rows"
        o.silent_wrong = done.returncode in (0, 1)
    res.append(o)

    for sig, label, wait in ((signal.SIGTERM, "SIGTERM while starting (0.5 s)", None),
                             (signal.SIGINT, "SIGINT mid-target", 5), (signal.SIGTERM, "SIGTERM at the last target", COUNT - 1)):
        if quick and wait is None:
            continue
        tmp = tempdir()
        out = tmp / "run"
        proc = start_rig("run", *plan, "--out", str(out))
        if wait is None:
            time.sleep(0.5)
        else:
            wait_rows(out, wait, proc)
        before = rows_written(out)
        proc.send_signal(sig)
        rc, text, hung = finish(proc)
        o = judge("processes and signals", label, out, None, rc, text, hung, before)
        if rc not in (130, 0, 1) and not hung:
            o.note += f" exit {rc}, the README says 130"
            o.wrong_exit = True
        res.append(o)
    return res


def with_suppress(f, *args):
    try:
        f(*args)
    except OSError:
        pass


# --- careless command lines and files -----------------------------------------------------

def _bad_usage(label: str, *args: str, expect=(2,), cls="command line", timeout: float = 600) -> Outcome:
    try:
        done = subprocess.run([sys.executable, "-m", "rig.cli", *args], env=ENV, cwd=ROOT, text=True,
                              capture_output=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return Outcome(cls, label, None, "", hang=True, note=f"no answer in {timeout:.0f} s")
    text = done.stdout + done.stderr
    o = Outcome(cls, label, done.returncode, last_line(text),
                traceback="Traceback (most recent call last)" in text)
    if done.returncode not in expect:
        o.silent_wrong = done.returncode in (0, 1)
        o.wrong_exit = not o.silent_wrong
        o.note = f"exit {done.returncode}, expected {expect}"
    return o


def cli_attacks(quick: bool) -> list:
    tmp = tempdir()
    a_file = tmp / "a-file"
    a_file.write_text("x")
    bad_toml = tmp / "bad.toml"
    bad_toml.write_text("[can\ninterface=")
    unknown = tmp / "unknown.toml"
    unknown.write_text('[can]\ninterface = "slcan"\nchanel = "/dev/null"\n')
    missing_tty = tmp / "missing.toml"
    missing_tty.write_text('[can]\ninterface = "slcan"\nchannel = "/dev/nonexistent-tty"\n'
                           '[telemetry]\nport = "/dev/nonexistent-tty2"\n')
    p = ("random", "-o", "count=3", "--rerun", "off")
    res = [
        _bad_usage("--seed -1", "run", *p, "--seed", "-1", "--out", str(tmp / "s1")),
        _bad_usage("--seed 2^32", "run", *p, "--seed", "4294967296", "--out", str(tmp / "s2")),
        _bad_usage("-o count=0", "run", "random", "-o", "count=0", "--rerun", "off", "--out", str(tmp / "c0")),
        _bad_usage("-o count=nan", "run", "random", "-o", "count=nan", "--rerun", "off", "--out", str(tmp / "cn")),
        _bad_usage("--controller pid,,pid", "run", *p, "--controller", "pid,,pid", "--out", str(tmp / "k1")),
        _bad_usage("--controller nope", "run", *p, "--controller", "nope", "--out", str(tmp / "k2")),
        _bad_usage("-o span_mm=inf", "run", *p, "-o", "span_mm=inf", "--out", str(tmp / "o1")),
        _bad_usage("-o tolerance_um=nan", "run", *p, "-o", "tolerance_um=nan", "--out", str(tmp / "o2")),
        _bad_usage("-o smc.p1 alone", "run", *p, "-o", "smc.p1=1", "--out", str(tmp / "o3")),
        _bad_usage("-o count=5 twice, different", "run", "random", "-o", "count=5", "-o", "count=6", "--rerun", "off",
                   "--out", str(tmp / "o4"), expect=(2, 0, 1)),
        _bad_usage("--out an existing file", "run", *p, "--out", str(a_file)),
        _bad_usage("--out under a file", "run", *p, "--out", str(a_file / "sub")),
        _bad_usage("--out in /proc (cannot be made)", "run", *p, "--out", "/proc/stagerig-run"),
        _bad_usage("--station broken TOML", "run", *p, "--station", str(bad_toml), "--out", str(tmp / "t1")),
        _bad_usage("--station unknown key", "run", *p, "--station", str(unknown), "--out", str(tmp / "t2")),
        _bad_usage("--station adapter not there", "run", *p, "--station", str(missing_tty), "--out", str(tmp / "t3"),
                   expect=(3,)),
        _bad_usage("rig report of no folder", "report", str(tmp / "none")),
        _bad_usage("rig resume of a file", "resume", str(a_file)),
        _bad_usage("rig compare with itself missing", "compare", str(tmp / "none"), str(tmp / "none2")),
    ]
    if quick:
        res = res[::2]
    return res


def files_attacks(quick: bool) -> list:
    """Run folders from last week, hand-edited or corrupt, a full disk, two runs at once."""
    tmp = tempdir()
    base = tmp / "base"
    p = ("random", "-o", "count=8", "--seed", "2", "--rerun", "off")
    first = run_rig("run", *p, "--out", str(base))
    assert first.returncode in (0, 1), first.stderr
    res = [
        _bad_usage("--out a run of another plan", "run", "profile", "--rerun", "off", "--out", str(base), cls="run folders"),
        _bad_usage("--out a run of another seed", "run", "random", "-o", "count=8", "--seed", "3", "--rerun", "off",
                   "--out", str(base), cls="run folders"),
    ]

    def copy(name: str) -> Path:
        d = tmp / name
        subprocess.run(["cp", "-r", str(base), str(d)], check=True)
        return d

    # hand-edited results: one row's error_um no longer what its target and reference say
    d = copy("edited")
    df = pd.read_csv(d / "results.csv")
    df.loc[0, "error_um"] = 50.0
    df.to_csv(d / "results.csv", index=False)
    res.append(_bad_usage("rig report of a row whose error_um disagrees with its reference_mm", "report", str(d),
                          expect=(2,), cls="run folders"))
    d = copy("garbage-row")
    with open(d / "results.csv", "a") as f:
        f.write("smc-ft,X,3,not-a-number,,,\n")
    res.append(_bad_usage("rig report of a garbage row", "report", str(d), cls="run folders"))
    d = copy("truncated")
    text = (d / "results.csv").read_text()
    (d / "results.csv").write_text(text[: len(text) - 15])
    res.append(_bad_usage("rig resume of a complete run whose last row was cut", "resume", str(d), "--rerun", "off",
                          expect=(0, 2),
                          cls="run folders"))
    d = copy("badjson")
    (d / "run.json").write_text("{not json")
    res.append(_bad_usage("rig report with corrupt run.json", "report", str(d), cls="run folders"))
    d = copy("badplan")
    meta = json.loads((d / "run.json").read_text())
    meta["plan"] = "nope"
    (d / "run.json").write_text(json.dumps(meta))
    res.append(_bad_usage("rig resume with run.json plan 'nope'", "resume", str(d), cls="run folders"))
    d = copy("dupe")
    text = (d / "results.csv").read_text().splitlines()
    (d / "results.csv").write_text("\n".join(text + [text[1]]) + "\n")
    res.append(_bad_usage("rig report with a duplicated row", "report", str(d), cls="run folders"))
    d = copy("far-miss")  # one target missed by 12 mm (a move stopped short), consistently
    df = pd.read_csv(d / "results.csv")
    df.loc[0, ["encoder_mm", "reference_mm"]] = df.loc[0, "target_mm"] - 11.694
    df.loc[0, ["error_um", "pass"]] = (-11694.0, False)
    df.to_csv(d / "results.csv", index=False)
    res.append(_bad_usage("rig report of a run with a target missed by 12 mm", "report", str(d), expect=(1,),
                          cls="run folders", timeout=60))
    d = copy("reseeded")
    meta = json.loads((d / "run.json").read_text())
    meta["seed"] = 99
    (d / "run.json").write_text(json.dumps(meta))
    (d / "summary.json").unlink(missing_ok=True)
    text = (d / "results.csv").read_text().splitlines()
    (d / "results.csv").write_text("\n".join(text[:5]) + "\n")  # interrupted after 4 targets
    res.append(_bad_usage("rig resume after run.json's seed was edited (kept rows of seed 2)", "resume", str(d),
                          "--rerun", "off", expect=(2,), cls="run folders"))
    res.append(_bad_usage("rig compare a corrupt run.json with a good run", "compare", str(tmp / "badjson"), str(base),
                          cls="run folders"))

    full = Path("/tmp/brk/full")
    if os.path.ismount(full):
        res.append(_bad_usage("--out on a full disk (48 KiB tmpfs)", "run", "random", "-o", "count=200", "--rerun", "off",
                              "--out", str(full / f"run-{time.time_ns()}"), expect=(2, 3), cls="run folders"))

    # two runs at once into one folder
    both = tmp / "both"
    a = start_rig("run", *p, "--out", str(both))
    b = start_rig("run", *p, "--out", str(both))
    ra, ta, ha = finish(a, 120)
    rb, tb, hb = finish(b, 120)
    n = len(pd.read_csv(both / "results.csv")) if (both / "results.csv").exists() else 0
    o = Outcome("run folders", "two runs at once into one --out", ra if ra else rb, last_line(tb if ra in (0, 1) else ta),
                hang=ha or hb, traceback="Traceback (most recent" in ta + tb)
    if n != 8:  # both wrote into one results.csv
        o.silent_wrong = ra in (0, 1) or rb in (0, 1)  # a verdict on the mixed rows
        o.lost = int(not o.silent_wrong)  # else the folder's results cannot be read any more
        o.note = f"exits {ra}/{rb}, {n} rows"
    res.append(o)
    return res
