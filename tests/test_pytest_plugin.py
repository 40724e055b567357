"""The stagerig pytest plugin (rig/pytest_plugin.py) as a user's suite meets it, through
pytester: its prefixed options, a bad station file, and one stage for the session that each
test finds in a known state."""

from __future__ import annotations

import pytest

MODULE_OF_THREE_TESTS = """
    import pytest
    from drivers import AxisState, CommandRejected

    seen = {}

    def test_a_move_lands_and_is_left_in_an_emergency_stop(stage):
        seen["pid"] = stage.simulator.process.pid
        assert stage.simulator.endpoints["seed"] == 7
        done = stage.client.move_and_wait("X", 2e-3)
        assert abs(stage.reference.read("X", done.tick + 4902) - 2e-3) <= 2e-6
        stage.client.set_controller("Y", "pid")
        stage.client.move("Y", 3e-3)
        stage.client.estop()
        with pytest.raises(CommandRejected):
            stage.client.move("X", 0.0)

    def test_the_next_finds_the_same_stage_cleared_and_at_zero(stage):
        assert stage.simulator.process.pid == seen["pid"]  # one plant-sim for the session
        for axis in ("X", "Y"):
            status = stage.client.status(axis)
            assert status.state == AxisState.IDLE and abs(status.position_m) <= 5e-6
        stage.client.move_and_wait("Y", 1e-3)

    def test_and_so_does_a_third(stage):
        assert stage.simulator.process.pid == seen["pid"]
        assert abs(stage.client.status("Y").position_m) <= 5e-6
"""


def test_the_options_are_prefixed(pytester):
    result = pytester.runpytest("--help")
    assert result.ret == 0
    result.stdout.fnmatch_lines(["*--stagerig-station=STATION_TOML*", "*--stagerig-seed=N*"])
    assert "--station " not in result.stdout.str() and "--stage-seed" not in result.stdout.str()


@pytest.mark.parametrize("how", ["option", "environment"])
def test_a_station_file_that_cannot_be_used_is_one_usage_error_before_any_test(pytester, monkeypatch, how):
    pytester.makepyfile("def test_never_runs(stage):\n    raise AssertionError('ran')\n")
    station = pytester.path / "bench.toml"
    station.write_text('name = "bench"\n[can]\ninterface = "no-such-interface"\n')
    if how == "environment":
        monkeypatch.setenv("STAGERIG_STATION", str(station))
        result = pytester.runpytest()
    else:
        result = pytester.runpytest("--stagerig-station", str(station))
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--stagerig-station: station file *bench.toml: [[]can[]] interface "
                                 "'no-such-interface' is not a python-can interface*"])
    assert "Traceback" not in result.stderr.str() + result.stdout.str()


@pytest.mark.e2e
def test_one_stage_for_the_session_in_a_known_state_before_each_test(pytester):
    pytester.makepyfile(MODULE_OF_THREE_TESTS)
    result = pytester.runpytest_subprocess("--stagerig-seed", "7", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=3)
