"""Same seed, same results.csv, byte for byte (the stage ticks included): over repeated
runs, with both cores busy, over the virtual bus and slcan (vcan0: test_vcan.py), with CAN frames lost,
on a station's one plant-sim for every controller as on a fresh one per controller, and
after a kill and `rig resume`. And the lockstep clock itself, frame by frame."""

from __future__ import annotations

import contextlib
import filecmp
import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pandas as pd
import pytest

from drivers import StageClient, protocol
from plant_sim.bench import sim_protocol
from plant_sim.bench.in_process import InProcessStage
from plant_sim.model import Stage
from rig import runner
from rig.errors import RunDirectoryError
from rig.station import Station
from rig.testing import (
    ENV,
    ROOT,
    plant_sim_process,
    recorded_plant_sim_pid,
    run_rig,
    wait_for,
    wait_for_rows,
)

PLAN = ("random", "-o", "count=16", "--controller", "pid,smc-ft", "--seed", "3", "--rerun", "off")
_channels = itertools.count()


def run_on_the_virtual_bus(out: Path, count: int = 16, controllers: tuple[str, ...] = ("pid", "smc-ft")) -> Path:
    """PLAN on one in-process plant-sim on python-can's virtual bus, as a station (one stage
    for every controller)."""
    spec = runner.RunSpec(plan="random", controllers=list(controllers), seed=3,
                          options=runner.plan_options("random", {"count": count}))
    channel = f"det-{next(_channels)}"
    with InProcessStage(channel=channel, seed=3, telemetry=True) as sim:
        station = Station(name="virtual", simulated=False, plant_sim=True,
                          can={"interface": "virtual", "channel": channel}, telemetry_port=sim.telemetry.path)
        runner.run(spec, station, out, rerun="off")
    return out


def same_bytes(a: Path, b: Path) -> bool:
    return filecmp.cmp(a / "results.csv", b / "results.csv", shallow=False)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory) -> Path:
    """The plan run the default way: a fresh plant-sim process per controller, idle host."""
    out = tmp_path_factory.mktemp("det") / "reference"
    done = run_rig("run", *PLAN, "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert len(pd.read_csv(out / "results.csv")) == 32
    return out


@pytest.fixture(scope="module")
def virtual_run(tmp_path_factory) -> Path:
    """The same plan on one in-process plant-sim on python-can's virtual bus, as a station
    (one stage for every controller)."""
    return run_on_the_virtual_bus(tmp_path_factory.mktemp("det") / "virtual")


@pytest.mark.e2e
def test_repeated_runs_give_the_same_bytes(reference_run, tmp_path):
    again = tmp_path / "again"
    assert run_rig("run", *PLAN, "--out", str(again)).returncode == 0
    assert same_bytes(reference_run, again)


@contextlib.contextmanager
def both_cores_busy():
    # niced, so the machine's other work goes on; every core is still kept busy
    spinners = [subprocess.Popen([sys.executable, "-c", "import os; os.nice(10)\nwhile True: pass"])
                for _ in range(os.cpu_count() or 2)]
    try:
        yield
    finally:
        for proc in spinners:
            proc.kill()
            proc.wait()


@pytest.mark.e2e
def test_a_busy_host_gives_the_same_bytes(reference_run, tmp_path):
    loaded = tmp_path / "loaded"
    with both_cores_busy():
        done = run_rig("run", *PLAN, "--out", str(loaded))
    assert done.returncode == 0, done.stderr
    assert same_bytes(reference_run, loaded)


@pytest.mark.e2e
def test_one_station_stage_for_every_controller_on_the_virtual_bus_gives_the_same_bytes(reference_run, virtual_run):
    assert same_bytes(reference_run, virtual_run)


@pytest.mark.e2e
def test_a_station_file_naming_a_plant_sim_on_slcan_gives_the_same_bytes(reference_run, tmp_path):
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "1", "--speed", "max", "--seed", "3") as endpoints:
        station = tmp_path / "station.toml"
        station.write_text(f'plant_sim = true\n[can]\ninterface = "slcan"\nchannel = "{endpoints["can"][0]}"\n'
                           f'bitrate = 1000000\n[can.options]\nsleep_after_open = 0\n[telemetry]\nport = "{endpoints["telemetry"]}"\n')
        out = tmp_path / "station"
        done = run_rig("run", *PLAN, "--out", str(out), "--station", str(station))
        assert done.returncode == 0, done.stderr
        # the rig let go of the clock: a plain client finds the stage free running again
        bus = can.Bus(interface="slcan", channel=endpoints["can"][0], bitrate=1_000_000, sleep_after_open=0)
        with StageClient(bus) as client:
            first = client.ping()
            wait_for(lambda: client.ping() > first, 10, "the stage clock running free")
        bus.shutdown()
    assert same_bytes(reference_run, out)


@pytest.mark.e2e
def test_a_hand_started_plant_sim_of_another_seed_is_refused_before_anything_is_measured(tmp_path):
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "1", "--speed", "max", "--seed", "5") as endpoints:
        station = tmp_path / "station.toml"
        station.write_text(f'plant_sim = true\n[can]\ninterface = "slcan"\nchannel = "{endpoints["can"][0]}"\n'
                           f'bitrate = 1000000\n[can.options]\nsleep_after_open = 0\n[telemetry]\nport = "{endpoints["telemetry"]}"\n')
        out = tmp_path / "other-seed"
        done = run_rig("run", "random", "-o", "count=3", "--seed", "0", "--rerun", "off", "--out", str(out),
                       "--station", str(station))
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "draws its stage from --seed 5" in lines[0], done.stderr
    assert not out.exists()


@pytest.mark.e2e
def test_resume_after_the_stage_is_killed_gives_the_same_bytes(reference_run, tmp_path):
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", *PLAN, "--out", str(cut)], env=ENV, cwd=ROOT,
                            text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for_rows(proc, cut, 16 + 5)
    os.kill(recorded_plant_sim_pid(cut), signal.SIGKILL)  # the plant-sim of the second controller
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 3, err
    assert 21 <= len(pd.read_csv(cut / "results.csv")) < 32
    done = run_rig("resume", str(cut), "--rerun", "off")
    assert done.returncode == 0, done.stderr
    assert same_bytes(reference_run, cut)


def test_resume_on_a_real_stage_goes_straight_to_the_first_unfinished_target(tmp_path):
    """Without lockstep (a real stage), finished targets are not driven again: the stage goes
    to where the last finished one left it, then on with the rest."""
    spec = runner.RunSpec(plan="random", controllers=["smc-ft"], seed=1, options=runner.plan_options("random", {"count": 6}))
    channel = f"det-{next(_channels)}"
    out = tmp_path / "real"
    with InProcessStage(channel=channel, seed=1, telemetry=True) as sim:
        station = Station(name="bench", simulated=False, can={"interface": "virtual", "channel": channel},
                          telemetry_port=sim.telemetry.path)
        runner.run(spec, station, out, rerun="off")
        lines = (out / "results.csv").read_text().splitlines(keepends=True)
        (out / "results.csv").write_text("".join(lines[:4]))  # as if it died after 3 targets
        (out / "extras.json").unlink()
        summary = runner.run(spec, station, out, rerun="off")
    # the 3 kept rows could not be replayed: the summary, the report and the run's last lines say so
    assert summary["unchecked_rows"] == {"smc-ft": 3}
    assert "3 of smc-ft rows measured before the interruption are scored as results.csv held them, unchecked" \
        in (out / "report.md").read_text()
    frames = list(can.LogReader(str(out / "can-smc-ft-2.asc")))  # the resume's own CAN trace
    moves = [protocol.decode(f, scaling=True)[1]["target"] for f in frames
             if f.arbitration_id == protocol.message("MOVE").frame_id and not f.is_rx]
    targets = pd.read_csv(out / "results.csv")["target_mm"].tolist()
    assert len(targets) == 6 and (out / "results.csv").read_text().startswith("".join(lines[:4]))
    assert [round(m * 1e3, 4) for m in moves] == [round(t, 4) for t in targets[2:]]



def test_resume_on_a_real_stage_refuses_finished_rows_of_other_targets(tmp_path):
    """A real stage cannot replay the finished targets to check them; their targets can be checked:
    results.csv with another seed's rows (copied from last week's folder) is refused, exit 2's kind."""
    spec = runner.RunSpec(plan="random", controllers=["smc-ft"], seed=1, options=runner.plan_options("random", {"count": 4}))
    other = runner.RunSpec(plan="random", controllers=["smc-ft"], seed=2, options=spec.options)
    channel = f"det-{next(_channels)}"
    with InProcessStage(channel=channel, seed=1, telemetry=True) as sim:
        station = Station(name="bench", simulated=False, can={"interface": "virtual", "channel": channel},
                          telemetry_port=sim.telemetry.path)
        runner.run(other, station, tmp_path / "seed2", rerun="off")
        runner.run(spec, station, tmp_path / "seed1", rerun="off")
        kept = (tmp_path / "seed2" / "results.csv").read_text().splitlines(keepends=True)[:3]
        (tmp_path / "seed1" / "results.csv").write_text("".join(kept))  # two of seed 2's rows
        (tmp_path / "seed1" / "extras.json").unlink()
        with pytest.raises(RunDirectoryError, match=r"smc-ft X target 0 is .* mm in this plan and .* mm in results.csv"):
            runner.run(spec, station, tmp_path / "seed1", rerun="off")
    assert (tmp_path / "seed1" / "results.csv").read_text() == "".join(kept)  # nothing added

# ---- the lockstep clock, frame by frame ----------------------------------------

@pytest.fixture
def raw_stage():
    channel = f"det-raw-{next(_channels)}"
    with InProcessStage(channel=channel, seed=0) as sim:
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            yield sim, bus
        finally:
            bus.shutdown()


def _control(bus: can.BusABC, **fields) -> can.Message:
    frame = sim_protocol.encode(sim_protocol.CONTROL, **fields)
    bus.send(frame)
    return frame


def _answer(bus: can.BusABC, seq: int, timeout: float = 10.0, seen: list | None = None) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = bus.recv(0.5)
        if frame is None:
            continue
        if seen is not None:
            seen.append(frame)
        fields = sim_protocol.decode(frame)
        if fields is not None and frame.arbitration_id == sim_protocol.CLOCK.frame_id and fields["seq"] == seq:
            return fields
    raise AssertionError(f"no SIM_CLOCK seq {seq}")


def test_lockstep_holds_the_clock_runs_to_the_grant_or_the_next_event_and_answers_a_retry_again(raw_stage):
    sim, bus = raw_stage
    _control(bus, seq=1, lockstep=1, reset=1, until=0)
    assert _answer(bus, 1) == {"seq": 1, "lockstep": 1, "event": 0, "running": 0, "busy": 0, "held": 0, "tick": 0}
    # ten of the server's steps (a call runs between two): free running, each would run the clock
    assert {sim.call(lambda stage: stage.tick) for _ in range(10)} == {0}
    _control(bus, seq=2, lockstep=1, until=1000)
    assert _answer(bus, 2)["tick"] == 1000
    move = protocol.encode("MOVE", axis="X", seq=9, target=2e-3)
    bus.send(move)
    seen: list = []
    again = _control(bus, seq=3, lockstep=1, stop_on_event=1, until=10**9)
    answer = _answer(bus, 3, seen=seen)
    done = [protocol.decode(f)[1] for f in seen if f.arbitration_id == protocol.message("MOVE_DONE_TIME").frame_id]
    assert answer["event"] == 1 and len(done) == 1 and done[0]["tick"] == answer["tick"] - 1  # stopped right after it
    bus.send(again)  # a retry: the same answer, the clock not run again
    assert _answer(bus, 3) == answer
    assert sim.call(lambda stage: stage.tick) == answer["tick"]
    assert answer["busy"] == 0  # the move has ended: no axis busy
    _control(bus, seq=7, lockstep=1, stop_on_event=1, until=10**9)  # no move under way: nothing to run to
    assert _answer(bus, 7) == answer | {"seq": 7, "event": 0}
    retried = _control(bus, seq=11, lockstep=1, until=answer["tick"] + 10)
    assert _answer(bus, 11)["busy"] == 0
    bus.send(protocol.encode("MOVE", axis="Y", seq=10, target=1e-3))  # the clock held: Y starts, and waits
    wait_for(lambda: sim.call(lambda stage: stage.state("Y")) == protocol.AxisState.MOVING, 5, "Y moving")
    bus.send(retried)  # a retry's answer says how the axes are now, not as when it was first answered
    assert _answer(bus, 11) == {"seq": 11, "lockstep": 1, "event": 0, "running": 0, "busy": 0b10,
                                "held": 0, "tick": answer["tick"] + 10}
    _control(bus, seq=13, lockstep=1, stop_on_event=1, until=10**9)  # let Y come to its end
    answer = _answer(bus, 13)
    long = _control(bus, seq=8, lockstep=1, until=answer["tick"] + 10**8)  # hours of stage time
    bus.send(long)  # a retry while it runs: "still running", so a busy simulator is not taken for a frozen one
    running = _answer(bus, 8)
    assert running["running"] == 1 and answer["tick"] <= running["tick"] < answer["tick"] + 10**8
    _control(bus, seq=4, lockstep=0)  # a new request ends the grant
    assert _answer(bus, 4)["lockstep"] == 0
    wait_for(lambda: sim.call(lambda stage: stage.tick) != answer["tick"], 5, "the clock running free again")


def test_reset_gives_the_power_up_state_of_the_seed(raw_stage):
    sim, bus = raw_stage
    bus.send(protocol.encode("MOVE", axis="X", seq=1, target=3e-3))
    _control(bus, seq=5, lockstep=1, stop_on_event=1, until=10**9)
    _answer(bus, 5)
    assert sim.call(lambda stage: stage.encoder_counts("X")) != 0
    _control(bus, seq=6, lockstep=1, reset=1, until=0)
    assert _answer(bus, 6)["tick"] == 0
    assert sim.call(lambda stage: stage.axis_records().tobytes()) == Stage(seed=0).axis_records().tobytes()


@pytest.mark.e2e
def test_lost_can_frames_give_the_same_bytes(reference_run, tmp_path):
    """Retries re-send what was lost while the clock is held, so even a lossy bus changes nothing."""
    lossy = tmp_path / "lossy"
    done = run_rig("run", *PLAN, "--out", str(lossy), "--plant-sim-arg=--drop-rate=0.01")
    assert done.returncode == 0, done.stderr
    assert same_bytes(reference_run, lossy)
