"""The seams between the DC stage and the stepper: what one kind of stage cannot run is refused
in one line and exit 2 before anything moves (a plan that needs OPEN_LOOP, a campaign unit's
DC parameters), and a hand-started stage of the other kind says which controller to use."""

from __future__ import annotations

import pytest

from rig.testing import run_rig
from rig.testing.processes import plant_sim_process
from test_plans import STAGES, find_plan, plan_names
from tests.test_cli_inputs import rig_in_process

STEPPER_STATION = "docs/station.stepper.toml"
UNIT_SPEC = 'seed = 7\nunits = 2\ncontrollers = ["smc-ft"]\n[plans.random]\ncount = 5\n' \
            '[vary]\n"friction.Fc" = { dist = "normal", mean = 1.34, std = 0.10 }\n'


def test_every_installed_plan_names_the_stages_it_runs_on():
    stages = {name: find_plan(name).stages for name in plan_names()}
    assert stages["impulse"] == ("dc",)  # it drives OPEN_LOOP, which the stepper stage has not
    assert all(set(kinds) <= set(STAGES) and kinds for kinds in stages.values())


@pytest.mark.parametrize("args, why", [
    (["impulse", "-o", "places=2", "--station", STEPPER_STATION],
     "plan impulse runs on the dc stage only, not on the stepper stage (controller stepper)"),
    (["impulse", "-o", "places=2", "--plant-sim-arg=--stage=stepper"], "plan impulse runs on the dc stage only"),
    (["random", "--unit", "{spec}:1", "--station", STEPPER_STATION],
     "a campaign unit is a DC stage (its friction, motor and gains); the simulated stepper stage of station "
     "simulated VHX-6000 stepper stage cannot take it"),
    (["random", "--unit", "{spec}:1", "--plant-sim-arg=--stage=stepper"], "a campaign unit is a DC stage"),
    (["random", "--unit", "{spec}:1", "--station", "{real}"], "--unit is for a stage the rig simulates: station real is not one"),
    (["random", "--plant-sim-arg=--drop-rate=0.1", "--station", "{real}"],
     "--plant-sim-arg is for a stage the rig simulates: station real is not one"),
])
def test_what_the_stage_cannot_run_is_one_line_and_exit_2_before_it_starts(capsys, tmp_path, args, why):
    spec, real = tmp_path / "spec.toml", tmp_path / "real.toml"
    spec.write_text(UNIT_SPEC)
    real.write_text('[can]\ninterface = "virtual"\nchannel = "rig-no-stage"\n[telemetry]\nport = "/dev/rig-no-such-port"\n')
    args = [a.format(spec=spec, real=real) for a in args]
    code, lines = rig_in_process(capsys, "run", *args, "--rerun", "off", "--out", tmp_path / "run")
    assert code == 2 and len(lines) == 1 and why in lines[0], lines
    assert not (tmp_path / "run").exists()


def test_a_unit_on_a_simulated_dc_station_keeps_its_parameters(tmp_path):
    from rig.cli import _station_with
    from rig.station import Station

    path = tmp_path / "dc.toml"
    path.write_text('[simulator]\nstage = "dc"\n')
    where = _station_with(Station.load(path), ["--params-json", "{}"], "spec.toml:1")
    assert where.simulator_args == ("--stage", "dc", "--params-json", "{}")  # run.json records them, for resume


@pytest.mark.e2e  # starts plant-sim and runs the rig as a process
@pytest.mark.parametrize("stage, controller, advice", [
    ("stepper", "smc-ft", "it runs open loop, as the stepper stage does: run it with --controller stepper"),
    ("dc", "stepper", "it is a closed-loop DC stage: run it with --controller pid, smc or smc-ft"),
])
def test_a_hand_started_stage_of_the_other_kind_says_which_controller_to_use(tmp_path, stage, controller, advice):
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "1", "--speed", "max", "--stage", stage) as endpoints:
        station = tmp_path / "station.toml"
        station.write_text(f'name = "bench"\nplant_sim = true\n[can]\ninterface = "slcan"\nchannel = "{endpoints["can"][0]}"\n'
                           f'bitrate = 1000000\n[can.options]\nsleep_after_open = 0\n[telemetry]\nport = "{endpoints["telemetry"]}"\n')
        out = tmp_path / "run"
        done = run_rig("run", "random", "-o", "count=2", "--controller", controller, "--station", station,
                       "--rerun", "off", "--out", out)
    lines = [line for line in done.stderr.splitlines() if line.strip() and "━" not in line]
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert lines == [f"rig: the stage on bench refused controller {controller}: {advice}"]  # no resume advice
    assert not out.exists()  # nothing was measured: nothing is left behind


@pytest.fixture
def rig_checks_wider_than_the_stage(monkeypatch):
    """The rig's -o check as wide as the PROFILE and SMC_PARAM frames (a real stage may take less than
    docs/protocol.md says, which the rig checks against): what the stage then refuses is the stage's word."""
    import dataclasses

    from test_plans.options import GAINS

    monkeypatch.setitem(GAINS, "profile.vmax", dataclasses.replace(GAINS["profile.vmax"], high=0.16777215))
    monkeypatch.setitem(GAINS, "smc.p1", dataclasses.replace(GAINS["smc.p1"], low=-1e9, above_low=False))


REFUSED = {
    "profile": (["-o", "profile.accel=0.5", "-o", "profile.vmax=0.15"],
                "refused the run's setting profile.accel=0.5 with profile.vmax=0.15 (PROFILE X: NACK BAD_PARAMETER)"),
    "smc gain": (["-o", "smc.p1=-1", "-o", "smc.p2=0.0077", "-o", "smc.mu=1.068", "-o", "smc.d=20e-6"],
                 "refused the run's setting smc.p1=-1 (SMC_PARAM X: NACK BAD_PARAMETER)"),
}


@pytest.mark.e2e  # starts plant-sim
@pytest.mark.parametrize("settings, says", REFUSED.values(), ids=REFUSED)
def test_a_setting_the_stage_refuses_is_one_line_exit_2_without_resume_advice(
        capsys, tmp_path, rig_checks_wider_than_the_stage, settings, says):
    out = tmp_path / "run"
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=5", "--rerun", "off", "--out", out, *settings)
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"rig: the stage on simulated {says}: out of the range it takes"), lines
    assert "resume" not in lines[0]  # a resume would send the same setting again
    assert not out.exists()  # nothing was measured: nothing is left behind


@pytest.mark.e2e  # starts plant-sim
def test_resuming_a_run_whose_setting_the_stage_refuses_says_so_once_and_not_to_resume(
        capsys, tmp_path, rig_checks_wider_than_the_stage):
    from rig import runner

    options = runner.plan_options("random", {"count": 5, "profile.accel": 0.5, "profile.vmax": 0.15})
    runner.RunSpec("random", ["smc-ft"], 0, options, station={"name": "simulated", "simulated": True}).save(tmp_path)
    code, lines = rig_in_process(capsys, "resume", tmp_path, "--rerun", "off")
    assert code == 2 and len(lines) == 1, lines
    assert "refused the run's setting profile.accel=0.5 with profile.vmax=0.15 (PROFILE X: NACK BAD_PARAMETER)" in lines[0]
    assert lines[0].endswith(f"{tmp_path} is kept, but a resume would send the same setting"), lines
    assert "continue with" not in lines[0]


@pytest.mark.e2e  # starts plant-sim
def test_a_command_the_stage_refuses_in_the_middle_of_a_plan_is_still_the_stages(capsys, tmp_path, monkeypatch):
    """Only the run's settings, sent before any target, are the user's: a NACK once the plan runs stays exit 3."""
    from drivers import CommandRejected, StageClient
    from drivers.protocol import ErrorCode

    def refused_move(self, *args, **kwargs):
        raise CommandRejected(ErrorCode.BAD_PARAMETER, "the stage refused MOVE X (seq 1) (target=0.001)", command="MOVE")

    monkeypatch.setattr(StageClient, "move_together", refused_move)  # the plans' moves (test_plans.base.move_and_wait)
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=5", "--rerun", "off", "--out", tmp_path / "run")
    assert code == 3 and lines[-1].startswith("CommandRejected: BAD_PARAMETER"), lines
    assert "continue with: rig resume" in lines[-1]


def test_a_parameters_file_is_recorded_by_its_contents(tmp_path):
    """run.json keeps what the stage was, not where it was read from: a resume after the file
    was edited (or removed) runs the stage the run began with."""
    from rig.cli import _station_with
    from rig.station import Station

    params = tmp_path / "stage.json"
    params.write_text('{\n  "friction.Fc": 1.2\n}\n')
    where = _station_with(Station(), [f"--params-json={params}", "--drop-rate", "0"], None)
    assert where.simulator_args == ("--params-json", '{"friction.Fc":1.2}', "--drop-rate", "0")
    params.write_text('{"friction.Fc": 9.9}')
    assert _station_with(Station(simulator_args=where.simulator_args), [], None) == where
