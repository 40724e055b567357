"""The simulated stepper stage (the paper's third system): its errors, its one controller,
its commands over CAN, the station that selects it, and the rig's plans on it."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from drivers import protocol
from drivers.errors import CommandRejected
from drivers.protocol import AxisState, ErrorCode
from plant_sim.bench.can_node import StageNode
from plant_sim.bench.in_process import InProcessStage
from plant_sim.model import Rejected
from plant_sim.model.stepper import StepperStage
from plant_sim.model.stepper_kernel import MAP_DRAG
from plant_sim.model.stepper_params import StepperParams
from rig.station import Station, StationError
from rig.testing import ROOT, run_rig
from test_plans.targets import random_targets
from tests.test_cli_inputs import rig_in_process

FULL_STEP_UM = 5.0
STEPPER_STATION = str(ROOT / "docs" / "station.stepper.toml")


def scored(stage, targets, axis="X"):
    """Move to each target, read the reference 500 ms after done: errors in um and each move's direction."""
    errors, directions, here = [], [], 0.0
    for target in targets:
        stage.move_and_wait(axis, float(target))
        stage.run_for(0.5)
        errors.append((stage.reference_m(axis) - target) * 1e6)
        directions.append(np.sign(target - here))
        here = target
    return np.array(errors), np.array(directions)


@pytest.fixture(scope="module")
def random_run():
    stage = StepperStage(seed=0)
    targets = random_targets(300, seed=0, span=38e-3)
    errors, directions = scored(stage, targets)
    return stage, errors, directions


def test_a_random_run_lands_within_a_micrometre_and_loses_no_step(random_run):
    stage, errors, _ = random_run
    assert stage.lost_steps("X") == 0
    assert np.mean(np.abs(errors) <= 2.0) >= 0.99
    assert abs(errors.mean()) < 0.3 and 0.2 < errors.std() < 0.8


def _tightest_spot(stage) -> float:
    drag = stage._maps[0, MAP_DRAG]
    peak = stage._map_x0 + int(np.argmax(drag)) / stage._map_inv_dx
    return round(peak / 0.2e-6) * 0.2e-6


def test_where_it_misses_it_stops_short_in_x_by_about_a_full_step_whichever_way_it_came():
    """The failures of Table III's row: a tight spot loads the motor toward pull-out, and the rotor's
    load angle (a full step at pull-out) and the drive's windup leave the carriage short of the
    target. Every move ends travelling in +x (a move in -x overshoots and comes back), so short is
    always -x: the paper's -5 um."""
    stage = StepperStage(seed=0)
    target = _tightest_spot(stage)
    for approach in (-1, 1):
        stage.move_and_wait("X", target + approach * 2e-3)
        error = scored(stage, [target])[0][0]
        assert -FULL_STEP_UM - 1 < error < -FULL_STEP_UM + 1.5
    assert stage.lost_steps("X") == 0


def test_without_the_unidirectional_approach_a_move_in_minus_x_misses_the_other_way():
    params = StepperParams()
    direct = replace(params, firmware=replace(params.firmware, approach_overtravel=0.0))
    stage = StepperStage(seed=0, params=direct)
    target = _tightest_spot(stage)
    stage.move_and_wait("X", target + 2e-3)
    assert scored(stage, [target])[0][0] > 2.0  # came in -x: short of it in -x


def test_a_move_in_minus_x_runs_past_its_target_and_comes_back_in_plus_x():
    stage = StepperStage(seed=0)
    overtravel = stage.params.firmware.approach_overtravel
    stage.move_and_wait("X", 1e-3)
    stage.enable_trace(1, 1 << 16)
    done = stage.move_and_wait("X", 0.0)
    commanded = stage.take_trace()["X.encoder"] * 0.2e-6
    assert commanded.min() == pytest.approx(-overtravel, abs=0.2e-6)
    assert commanded[-1] == pytest.approx(0.0, abs=1e-12) and done.position_counts == 0


def test_it_misses_steps_only_when_the_ramps_load_it_past_pull_out():
    targets = random_targets(150, seed=1, span=38e-3)
    gentle = StepperStage(seed=0)
    hard = StepperStage(seed=0)
    for axis in ("X",):
        hard.set_profile(axis, 2.0, 50e-3)  # 5x the acceleration (35 % of the pull-out force), 0.6 mm ramps
    scored(gentle, targets)
    errors, _ = scored(hard, targets)
    assert gentle.lost_steps("X") == 0
    lost = hard.lost_steps("X")
    assert lost > 0 and lost % 4 == 0  # whole electrical periods of 4 full steps
    # open loop: the firmware never knows, so the targets after a miss carry it
    assert np.any(np.abs(errors) > 4 * FULL_STEP_UM - 3)


def test_a_push_by_hand_does_not_move_it():
    stage = StepperStage(seed=0)
    stage.move_and_wait("X", 3e-3)
    before = (stage.true_position_m("X"), stage.encoder_counts("X"), stage.status("X").state)
    stage.push("X", 20.0, 0.2)
    events = stage.run_for(1.0)
    assert events == []
    assert (stage.true_position_m("X"), stage.encoder_counts("X"), stage.status("X").state) == before


def test_same_seed_same_trace_bit_for_bit_and_reset_is_power_up():
    def trace(stage):
        stage.enable_trace(7)
        for target in (5e-3, -2.5e-3, 11e-3):
            stage.move("X", target)
            stage.move("Y", -target)
            stage.run(int(0.6 / 102e-6))
        return stage.take_trace()

    first, second = StepperStage(seed=3), StepperStage(seed=3)
    a, b = trace(first), trace(second)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    first.reset()
    c = trace(first)
    assert all(np.array_equal(a[k], c[k]) for k in a)
    other = trace(StepperStage(seed=4))
    assert not np.array_equal(a["X.reference"], other["X.reference"])


def test_the_encoder_field_is_the_commanded_microstep_and_the_reference_the_carriage():
    stage = StepperStage(seed=0)
    stage.enable_trace(1)
    stage.move("X", 1e-3)
    done = stage.run_until_done("X")
    trace = stage.take_trace()
    assert done.position_counts == 5000 and stage.encoder_counts("X") == 5000
    assert np.array_equal(np.diff(trace["X.encoder"]) >= 0, np.ones(len(trace["tick"]) - 1, bool))  # steps forward only
    assert np.all(np.abs(trace["X.reference"] - trace["X.encoder"] * 0.2e-6) < 4e-6)
    assert np.all(trace["X.voltage"] == 0) and np.all(trace["X.sigma"] == 0)


def test_its_one_controller_is_stepper_and_the_dc_commands_are_not_its_own():
    stage = StepperStage(seed=0)
    stage.set_controller("X", "stepper")
    for call, code in ((lambda: stage.set_controller("X", "smc-ft"), ErrorCode.BAD_PARAMETER),
                       (lambda: stage.set_smc("X", 1, 1, 1, 1), ErrorCode.UNKNOWN_COMMAND),
                       (lambda: stage.set_pid("X", 1, 1, 1), ErrorCode.UNKNOWN_COMMAND),
                       (lambda: stage.open_loop("X", 1.0, 10), ErrorCode.UNKNOWN_COMMAND)):
        with pytest.raises(Rejected) as err:
            call()
        assert err.value.code == code


@pytest.mark.parametrize("frame, code", [
    (protocol.encode("CONTROLLER", axis="X", seq=1, controller="stepper"), ErrorCode.OK),
    (protocol.encode("CONTROLLER", axis="X", seq=1, controller="smc-ft"), ErrorCode.BAD_PARAMETER),
    (protocol.encode("CONTROLLER", axis="X", seq=1, controller="pid"), ErrorCode.BAD_PARAMETER),
    (protocol.encode("SMC_PARAM", axis="X", seq=1, param="mu", value=1.0), ErrorCode.UNKNOWN_COMMAND),
    (protocol.encode("PID_PARAM", axis="X", seq=1, param="kp", value=1.0), ErrorCode.UNKNOWN_COMMAND),
    (protocol.encode("OPEN_LOOP", axis="X", seq=1, volts=1.0, ticks=10), ErrorCode.UNKNOWN_COMMAND),
    (protocol.encode("PROFILE", axis="X", seq=1, accel=6.0, vmax=0.01), ErrorCode.BAD_PARAMETER),
    (protocol.encode("MOVE", axis="X", seq=1, target=45e-3), ErrorCode.BEYOND_TRAVEL),
])
def test_its_firmware_answers_over_can(frame, code):
    node = StageNode(StepperStage(seed=0))
    (ack,) = [f for f in node.handle(frame) if protocol.decode(f)[0].name == "ACK"]
    assert protocol.decode(ack)[1]["code"] == code
    assert node.rejected == (code != ErrorCode.OK)


def test_the_dc_stage_refuses_the_stepper_controller():
    from plant_sim.model import Stage

    node = StageNode(Stage(seed=0))
    (ack,) = node.handle(protocol.encode("CONTROLLER", axis="X", seq=1, controller="stepper"))
    assert protocol.decode(ack)[1]["code"] == ErrorCode.BAD_PARAMETER


def test_the_drivers_run_it_over_a_bus():
    from drivers import StageClient

    with InProcessStage(channel="stepper-e2e", stage=StepperStage(seed=0)), \
            StageClient.open(interface="virtual", channel="stepper-e2e") as client:
        client.set_controller("X", "stepper")
        with pytest.raises(CommandRejected, match="BAD_PARAMETER"):
            client.set_controller("Y", "smc")
        x = client.move("X", 2.5e-3)
        y = client.move("Y", -1e-3)
        done_x, done_y = client.wait_done("X"), client.wait_done("Y")
        assert (done_x.seq, done_x.position_counts, done_y.seq, done_y.position_counts) == (x, 12500, y, -5000)
        assert done_x.fine_tune_loops == 0 and client.status("X").state == AxisState.IDLE


# ---- the station file and the rig ---------------------------------------------------
def test_a_simulator_station_selects_the_stepper_stage_and_its_controller(tmp_path):
    station = Station.load(STEPPER_STATION)
    assert station.simulated and station.simulator_args == ("--stage", "stepper")
    assert station.simulated_stage == "stepper" and station.default_controller == "stepper"
    station.check_controllers(["stepper"])
    with pytest.raises(StationError, match="has no controller smc-ft"):
        station.check_controllers(["smc-ft"])
    with pytest.raises(StationError, match="has no controller stepper"):
        Station().check_controllers(["stepper"])
    for text, why in (('[simulator]\nstage = "piezo"\n', "must be one of dc, stepper"),
                      ('[simulator]\nstage = "stepper"\n[can]\ninterface = "virtual"\n', r"takes no \[can\]"),
                      ('[simulator]\nstage = 1\n', "must be text"),
                      ('[simulator]\nspeed = "max"\n', r"unknown key \[simulator\] speed")):
        path = tmp_path / "station.toml"
        path.write_text(text)
        with pytest.raises(StationError, match=why):
            Station.load(path)


@pytest.mark.parametrize("args, why", [
    (["--station", STEPPER_STATION, "--controller", "smc-ft"], "has no controller smc-ft"),
    (["--controller", "stepper"], "has no controller stepper"),  # the DC stage
    (["--station", STEPPER_STATION, "-o", "pid.kp=1", "-o", "pid.ki=1", "-o", "pid.kd=1"], "no pid gains"),
    (["--plant-sim-arg=--stage=piezo"], "no stage 'piezo'"),
])
def test_rig_refuses_what_the_simulated_stage_does_not_have_in_one_line(capsys, tmp_path, args, why):
    code, lines = rig_in_process(capsys, "run", "random", *args, "-o", "count=3", "--out", tmp_path / "run", "--rerun", "off")
    assert code == 2 and len(lines) == 1 and why in lines[0]
    assert not (tmp_path / "run").exists()


@pytest.mark.e2e
def test_rig_gives_the_same_results_from_the_station_file_and_from_plant_sim_arg(tmp_path):
    runs = []
    for name, where in (("station", ["--station", "docs/station.stepper.toml"]), ("arg", ["--plant-sim-arg=--stage=stepper"])):
        done = run_rig("run", "random", *where, "-o", "count=12", "--out", str(tmp_path / name), "--rerun", "off")
        assert done.returncode in (0, 1), done.stdout + done.stderr
        runs.append((tmp_path / name / "results.csv").read_bytes())
    assert runs[0] == runs[1] and runs[0].count(b"\nrandom,stepper,X,") == 12


@pytest.mark.e2e
def test_rig_tile_scan_case_iv_on_the_stepper_station_in_its_time_band(tmp_path):
    """Table IV case IV: the stepper stage scans 14 x 15 mm in 31 s against the SMC stage's 37 s
    (0.84 of it); here in stage time against the simulated SMC stage's, within 0.74-0.94 of it."""
    times = {}
    for controller, where in (("smc-ft", ["--controller", "smc-ft"]), ("stepper", ["--station", "docs/station.stepper.toml"])):
        out = tmp_path / controller
        done = run_rig("run", "tile-scan", *where, "-o", "cases=IV", "--out", str(out), "--rerun", "off")
        assert done.returncode == 0, done.stdout + done.stderr
        summary = json.loads((out / "summary.json").read_text())["controllers"][controller]
        assert summary["tiles_scored"] == 24 + 5  # a row per axis move: 5 x 6 tiles, serpentine
        times[controller] = summary["case_times_s"]["IV"]
    assert 0.74 * times["smc-ft"] <= times["stepper"] <= 0.94 * times["smc-ft"]
    rows = pd.read_csv(tmp_path / "stepper" / "results.csv")
    assert set(rows["controller"]) == {"stepper"} and rows["pass"].all()
