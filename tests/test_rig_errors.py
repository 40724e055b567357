"""One error tree for the rig (rig/errors.py): each error carries its exit code and `rig`
exits with it, by class, with one line and no traceback; the drivers' errors (the
telemetry's too) are the stage's, exit 3."""

from __future__ import annotations

import inspect

import pytest

from drivers import StageError, StageTimeout, TelemetryGap, TelemetryTimeout
from rig import errors, runner
from tests.test_cli_inputs import rig_in_process

TREE = [cls for _, cls in inspect.getmembers(errors, inspect.isclass) if issubclass(cls, Exception)]


def test_every_rig_error_is_a_rig_error_with_the_exit_code_of_its_kind():
    assert {cls.__name__ for cls in TREE} == {
        "RigError", "BadInput", "StationError", "RunDirectoryError", "RunError", "StationUnreachable",
        "SimulatorError", "SimulatorNotStarted", "StageFrozen", "StageDied", "WrongStage", "SettingRefused", "RecordingFailed",
        "BeyondTravel"}
    for cls in TREE:
        assert issubclass(cls, errors.RigError)
        assert cls.exit_code == (errors.EXIT_USAGE if issubclass(cls, errors.BadInput) else errors.EXIT_STAGE), cls
    assert issubclass(TelemetryTimeout, StageTimeout) and issubclass(TelemetryGap, StageError)


def test_the_old_homes_still_name_the_same_classes():
    from rig import connection, results, simulator, station

    assert (station.StationError, results.RunDirectoryError, simulator.SimulatorError) == (
        errors.StationError, errors.RunDirectoryError, errors.SimulatorError)
    assert (runner.RunError, runner.StationUnreachable) == (errors.RunError, errors.StationUnreachable)
    assert (connection.StageDied, connection.StageFrozen) == (errors.StageDied, errors.StageFrozen)


@pytest.mark.parametrize("error, code, says", [
    (errors.StationError("station file s.toml: [can] bitrate must be 1..10000000 bit/s"), 2, "rig: station file s.toml"),
    (errors.RunDirectoryError("runs/x is in use by another rig (pid 7)"), 2, "rig: runs/x is in use"),
    (errors.StationUnreachable("cannot reach the stage (CAN pcan)"), 3, "rig: cannot reach the stage"),
    (errors.SettingRefused("the stage on bench refused the run's setting smc.p1=3 (SMC_PARAM X: NACK BAD_PARAMETER)"), 2,
     "rig: the stage on bench refused the run's setting smc.p1=3"),
    (errors.RecordingFailed("the Rerun recording could not start (--rerun spawn): no viewer"), 3,
     "rig: the Rerun recording could not start"),
    (errors.RecordingFailed("--rerun connect=x: Rerun cannot use this URL", users=True), 2, "rig: --rerun connect=x"),
    (errors.RunError("the station failed"), 3, "RunError: the station failed"),
    (errors.SimulatorError("plant-sim's bus went away"), 3, "SimulatorError: plant-sim"),
    (errors.SimulatorNotStarted("plant-sim did not report its endpoints within 120 s"), 3, "rig: plant-sim did not report"),
    (errors.BeyondTravel("target 41 mm beyond travel"), 2, "rig: target 41 mm beyond travel"),
    (errors.StageFrozen("the stage stopped answering: no telemetry"), 3, "StageFrozen: the stage stopped"),
    (errors.StageDied("plant-sim was killed (SIGKILL)"), 3, "the stage died: plant-sim was killed"),
    (StageTimeout("no answer from the stage to PING after 4 tries of 1 s"), 3, "StageTimeout: no answer"),
    (TelemetryTimeout("no telemetry up to stage tick 9 within 5.0 s"), 3, "TelemetryTimeout: no telemetry"),
    (TelemetryGap("no telemetry near stage tick 9"), 3, "TelemetryGap: no telemetry near"),
])
def test_a_run_that_ends_in_an_error_exits_with_its_code_and_says_why_in_one_line(
        capsys, tmp_path, monkeypatch, error, code, says):
    def run(*args, **kwargs):
        raise error

    monkeypatch.setattr(runner, "run", run)
    exit_code, lines = rig_in_process(capsys, "run", "random", "-o", "count=2", "--rerun", "off", "--out", tmp_path / "run")
    assert exit_code == code
    assert lines[0].startswith(says), lines
    assert len(lines) == 1, lines  # what failed and what to do, on one line
