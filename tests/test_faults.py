"""The rig under faults and bad input: CAN fuzz, telemetry fuzz, lost CAN frames,
emergency stop, targets beyond travel, a push by hand. (A dead stage: test_rig_e2e.)

The fuzzers are plain functions returning their counts, in rig/testing/faults.py, so
benchmarks/faults.py can print the table of a bigger campaign.
"""

from __future__ import annotations

import can
import numpy as np
import pytest

from drivers import AxisState, CommandRejected, ErrorCode, StageClient, StageFault, TargetOutOfRange
from rig.testing import run_rig, same_results, wait_for
from rig.testing.faults import can_fuzz, estop_stopping_distance, run_stage_for, telemetry_fuzz
from rig.testing.virtual import InProcessStage, virtual_channel


def test_can_fuzz_10000_frames_nacked_counted_and_the_stage_unmoved():
    r = can_fuzz(10_000)
    assert r["alive"]
    assert r["malformed_commands"] > 1000 and r["foreign"] > 1000
    assert r["rejected"] == r["malformed_commands"] == r["nacks"]  # every one nacked, and counted
    assert r["ignored"] >= r["foreign"]
    assert r["moved_counts"] == {"X": 0, "Y": 0}
    assert r["states"] == {"X": AxisState.IDLE, "Y": AxisState.IDLE}
    assert abs(r["landed_um"]) <= 2.0  # and a valid move right after still lands


def test_telemetry_fuzz_accepts_no_corrupted_frame_and_counts_what_it_dropped():
    r = telemetry_fuzz()
    decoded, damaged = r["decoded"], r["damaged"]
    good = sorted(set(range(r["frames"])) - damaged)
    assert sum(r["injected"].values()) > 100
    # no corrupted frame is accepted: exactly the intact ones come out, bit for bit in value
    assert decoded["seq"].tolist() == good
    for axis in ("X", "Y"):
        assert np.array_equal(decoded[f"{axis}.encoder"], r["expected"][f"{axis}.encoder"][good])
        assert np.array_equal(decoded[f"{axis}.voltage"], r["expected"][f"{axis}.voltage"][good])
    # resynchronised within one frame: the frame right after any damage or garbage is there
    assert all(i + 1 in set(good) for i in damaged if i + 1 < r["frames"] and i + 1 not in damaged)
    # the counters match what was injected
    counters = r["counters"]
    assert counters.frames == len(good)
    assert counters.frames_lost == len(damaged) - sum(1 for i in damaged if i == r["frames"] - 1)
    assert counters.bytes_discarded >= r["garbage_bytes"]


@pytest.mark.e2e
def test_lost_can_frames_change_no_result(tmp_path):
    """1 % of CAN frames dropped both ways: the idempotent retries carry the plan through."""
    plan = ("random", "-o", "count=40", "--controller", "smc-ft", "--seed", "3", "--rerun", "off")
    clean, lossy = tmp_path / "clean", tmp_path / "lossy"
    assert run_rig("run", *plan, "--out", str(clean)).returncode == 0
    done = run_rig("run", *plan, "--out", str(lossy), "--plant-sim-arg=--drop-rate=0.01")
    assert done.returncode == 0, done.stderr
    import pandas as pd

    assert "--drop-rate" in (lossy / "run.json").read_text()
    same_results(pd.read_csv(lossy / "results.csv"), pd.read_csv(clean / "results.csv"))


@pytest.fixture
def bench():
    channel = virtual_channel("faults")
    with InProcessStage(channel=channel, seed=0) as sim:
        with StageClient(can.Bus(interface="virtual", channel=channel)) as client:
            yield sim, client


def test_emergency_stop_halts_within_a_measured_bound(bench):
    sim, client = bench
    seconds, distance = estop_stopping_distance(sim, client)
    print(f"e-stop from 24 mm/s: still after {seconds * 1e3:.2f} ms of stage time, {distance * 1e6:.1f} um on")
    assert seconds < 20e-3 and distance < 30e-6  # measured: ~13 ms of bristle ringing, 5-20 um
    assert client.status("X").state == AxisState.ESTOP
    with pytest.raises(StageFault):
        client.wait_done("X", 1.0)
    with pytest.raises(CommandRejected):
        client.move("X", 0.0)
    client.clear("X")
    client.move_and_wait("X", 0.0)


def test_a_target_beyond_travel_is_refused_by_the_driver_and_by_the_firmware(bench):
    sim, client = bench
    sent_before = sim.node.rejected
    for target in (39.6e-3, -45e-3, float("nan"), float("inf")):
        with pytest.raises(TargetOutOfRange):
            client.move("X", target)
    assert sim.node.rejected == sent_before  # never sent
    client.travel_limits_m = (-1.0, 1.0)  # a driver told the wrong travel: the firmware still says no
    with pytest.raises(CommandRejected) as err:
        client.move("X", 45e-3)
    assert err.value.code == ErrorCode.BEYOND_TRAVEL
    assert client.status("X").position_counts == 0


def test_a_push_by_hand_is_reported_and_the_next_move_still_lands(bench):
    sim, client = bench
    client.move_and_wait("X", 2e-3)
    run_stage_for(client, 0.2)
    sim.call(lambda stage: stage.push("X", force_n=8.0, duration_s=0.03))
    wait_for(lambda: client.last_push("X") is not None, 10, "the PUSHED report")
    assert client.last_push("X") > 10000 + 25  # reported, pushed +X
    assert client.status("X").state == AxisState.IDLE
    client.move_and_wait("X", 2e-3)
    run_stage_for(client, 0.5)
    assert abs(sim.stage.reference_m("X") - 2e-3) <= 2e-6

