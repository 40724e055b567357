"""The plant-sim process and the rig around it: no orphan when the rig dies, a frozen
stage said to be frozen, and one simulated stage per vcan channel."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.simulator import ChannelLock, SimulatorError, SimulatorProcess
from rig.testing import ENV, ROOT, recorded_plant_sim_pid, wait_for, wait_for_rows

PARENT = """
import sys
import time
from rig.simulator import SimulatorProcess
sim = SimulatorProcess(seed=0, speed="max", extra_args=["--no-telemetry"], log_path=sys.argv[1]).start()
print(sim.process.pid, flush=True)
sys.stdin.read()  # until killed
"""


def state(pid: int) -> str:
    """The /proc state letter of pid, or '' once it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def wait_ended(pid: int, timeout_s: float) -> bool:
    """Gone, or a zombie (reparented to an init that may not reap it): it ran its last."""
    try:
        return wait_for(lambda: state(pid) in ("", "Z", "X"), timeout_s, f"the end of pid {pid}", poll_s=0.05)
    except TimeoutError:
        return False


@pytest.mark.e2e
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_plant_sim_ends_when_the_process_that_started_it_is_killed(tmp_path, sig):
    log = tmp_path / "plant-sim.log"
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(log)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    try:
        sim_pid = int(parent.stdout.readline())
        assert state(sim_pid) not in ("", "Z")
        parent.send_signal(sig)  # no clean-up runs: the rig's own stop() never comes
        parent.wait(10)
        assert wait_ended(sim_pid, 5.0), f"plant-sim {sim_pid} outlived its parent"
        assert "has ended: stopping" in log.read_text()
    finally:
        if parent.poll() is None:
            parent.kill()
        if state(sim_pid if "sim_pid" in locals() else -1) not in ("", "Z", "X"):
            os.kill(sim_pid, signal.SIGKILL)


@pytest.mark.e2e
def test_a_frozen_stage_is_reported_as_not_answering_not_as_killed(tmp_path):
    out = tmp_path / "frozen"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", "random", "-o", "count=30", "--seed", "6",
                             "--controller", "smc-ft", "--out", str(out), "--rerun", "off"],
                            env=ENV, cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sims: list[int] = []
    try:
        wait_for_rows(proc, out, 2, timeout_s=300)
        sims = [recorded_plant_sim_pid(out)]  # the plant-sim this rig started
        os.kill(sims[0], signal.SIGSTOP)
        _, err = proc.communicate(timeout=120)  # its ACK or telemetry timeout, then 5 s for SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in sims:
            if state(pid) not in ("", "Z", "X"):
                os.kill(pid, signal.SIGKILL)
    message = " ".join(err.split())
    assert proc.returncode == 3, err
    assert "StageFrozen: the stage stopped answering: no " in message and "was stopped (SIGSTOP)" in message
    assert "killed by signal" not in message and "died" not in message


# ---- one simulated stage per vcan channel -------------------------------------------
@pytest.fixture
def channel():
    name = f"vcan-test-{os.getpid()}"
    yield name
    ChannelLock(name).path.unlink(missing_ok=True)


def test_a_channel_lock_is_exclusive_until_released(channel):
    first, second = ChannelLock(channel), ChannelLock(channel)
    assert first.acquire()
    assert not second.acquire()
    assert second.holder() == f"pid {os.getpid()}"
    first.release()
    assert second.acquire()
    second.release()


def test_a_channel_lock_goes_with_every_process_holding_it(channel):
    lock = ChannelLock(channel)
    assert lock.acquire()
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE,
                             pass_fds=(lock.fileno(),))  # as plant-sim shares the rig's
    try:
        lock.release()
        assert not ChannelLock(channel).acquire()  # the child still holds it
    finally:
        child.kill()
        child.wait(5)
    other = ChannelLock(channel)
    assert other.acquire()  # a killed holder releases it
    other.release()


def test_a_second_run_on_a_held_vcan_falls_back_to_slcan(channel, monkeypatch):
    monkeypatch.setattr("rig.simulator.vcan_available", lambda name="vcan0": True)
    first, second = SimulatorProcess(channel=channel), SimulatorProcess(channel=channel)
    try:
        assert first.claim_transport() == "socketcan"
        assert second.claim_transport() == "slcan"
        with pytest.raises(SimulatorError, match="in use by another simulated run"):
            SimulatorProcess(channel=channel, transport="socketcan").claim_transport()
        first.stop()  # the run is over: the channel is free again
        third = SimulatorProcess(channel=channel)
        assert third.claim_transport() == "socketcan"
        third.stop()
    finally:
        first.lock.release()
        second.lock.release()


@pytest.mark.e2e
def test_plant_sim_whose_parent_ended_before_it_was_up_stops_at_once(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a pid that is not our parent (any more): as if the rig died while plant-sim started
    done = subprocess.run([sys.executable, "-m", "plant_sim.bench.cli", "--transport", "slcan", "--no-telemetry",
                           f"--exit-with-parent={gone.pid}"], env=ENV, cwd=ROOT, text=True,
                          capture_output=True, timeout=120, check=False)
    assert done.returncode == 0 and f"(pid {gone.pid}) has ended: stopping" in done.stderr


@pytest.mark.e2e
def test_the_rig_refuses_targets_beyond_the_simulated_stages_own_soft_limit_or_the_station_files(tmp_path):
    from drivers import TargetOutOfRange
    from rig.connection import Connection
    from rig.station import Station, StationError

    narrow = Station(simulator_args=("--no-telemetry", "--params-json", '{"travel.soft_limit": 0.02}'),
                     reference="encoder")
    with Connection(narrow, seed=0, directory=tmp_path, controller="smc-ft", can_log=False) as conn:
        assert conn.client.travel_limits_m == (-0.02, 0.02)  # as plant-sim's endpoints line says
        with pytest.raises(TargetOutOfRange):
            conn.client.move("X", 25e-3)
        with pytest.raises(StationError, match="no telemetry"):  # nothing to score against: said, not guessed
            conn.reference  # noqa: B018
    station = dataclasses.replace(narrow, soft_limit_mm=10.0)
    with Connection(station, seed=0, directory=tmp_path, controller="smc-ft", can_log=False) as conn:
        assert conn.client.travel_limits_m == (-0.01, 0.01)


@pytest.mark.parametrize("waiter", ["client", "lockstep clock"])
def test_a_bus_shut_down_under_a_waiting_call_wakes_it_at_once(waiter):
    """What the rig's watchdog does when plant-sim dies (on vcan the bus itself stays up)."""
    import threading

    import can

    from drivers import StageClient, StageError
    from rig.lockstep import LockstepClock

    client = StageClient(can.Bus(interface="virtual", channel=f"wake-{waiter}"), timeout=30.0, retries=0)
    call = client.ping if waiter == "client" else LockstepClock(client).start  # nobody answers either
    threading.Timer(0.3, client.bus.shutdown).start()
    began = time.monotonic()
    with pytest.raises(StageError):
        call()
    assert time.monotonic() - began < 5.0  # not the 30 s timeout
    client.close()


@pytest.mark.e2e
def test_plant_sim_is_the_installed_one_not_the_current_folders(tmp_path, monkeypatch):
    """Run from inside another checkout, the rig still starts its own stage model."""
    other = tmp_path / "plant_sim"
    other.mkdir()
    (other / "__init__.py").write_text("raise SystemExit('the plant_sim of the current folder')\n")
    monkeypatch.chdir(tmp_path)
    sim = SimulatorProcess(seed=0, speed="max", extra_args=["--no-telemetry"], log_path=tmp_path / "log").start()
    try:
        assert sim.endpoints["can"]
    finally:
        sim.stop()


@pytest.mark.e2e
def test_a_stage_whose_simulation_raises_is_a_death_with_its_last_word(tmp_path):
    """A 1 mOhm motor drives the simulation to NaN: plant-sim ends with its error, and the rig says the
    stage died (exit 3), not that a file could not be written."""
    from rig.testing import run_rig

    done = run_rig("run", "random", "-o", "count=3", "--rerun", "off", "--out", str(tmp_path / "out"),
                   '--plant-sim-arg=--params-json={"motor.R": 1e-3}')
    assert done.returncode == 3, done.stderr
    assert "the stage died" in done.stdout + done.stderr and "exited with code 70" in done.stdout + done.stderr
    assert "could not be written" not in done.stdout + done.stderr


@pytest.mark.e2e
def test_targets_beyond_the_stages_travel_are_bad_input_and_leave_no_folder(tmp_path):
    from rig.testing import run_rig

    done = run_rig("run", "random", "-o", "count=3", "--rerun", "off", "--out", str(tmp_path / "out"),
                   '--plant-sim-arg=--params-json={"travel.soft_limit": 0.01}')
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert done.returncode == 2 and "beyond travel" in lines[-1] and "do not fit this stage's travel" in lines[-1], lines
    assert not (tmp_path / "out").exists()


@pytest.mark.e2e
def test_a_stage_without_telemetry_is_refused_and_leaves_no_folder(tmp_path):
    """Nothing to score against: said in one line (exit 2), and no folder that advises a resume."""
    from rig.testing import run_rig

    done = run_rig("run", "random", "-o", "count=3", "--rerun", "off", "--out", str(tmp_path / "out"),
                   "--plant-sim-arg=--no-telemetry")
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "no telemetry" in lines[0], lines
    assert "rig resume" not in lines[0]
    assert not (tmp_path / "out").exists()
