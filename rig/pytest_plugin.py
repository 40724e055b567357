"""A pytest plugin for the users' own tests (installed with stagerig, loaded automatically):

    def test_lands_within_2um(stage):
        done = stage.client.move_and_wait("X", 5e-3)
        tick = done.tick + int(0.5 / 102e-6)
        assert abs(stage.reference.read("X", tick) - 5e-3) <= 2e-6

The stage is the simulated one (a plant-sim process, seed `--stagerig-seed`), or the real
one of `pytest --stagerig-station bench.toml` (or STAGERIG_STATION=bench.toml). One
connection to it serves the whole session (`stagerig_connection`); before each test that
asks for `stage`, the plugin brings the stage to a known state (labgrid's strategy idea):
see `known_state`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # the fixtures import them when used: loading the plugin costs every pytest run nothing
    from .connection import Connection
    from .station import Station

KNOWN_CONTROLLER = "smc-ft"  # the firmware's power-up controller
TELEMETRY_DIVIDER = 98  # a telemetry frame every 98 ticks (10 ms) for the reference sensor
_station_key = pytest.StashKey["Station"]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("stagerig", "stagerig: the stage of the `stage` fixture")
    group.addoption("--stagerig-station", default=os.environ.get("STAGERIG_STATION"), metavar="STATION_TOML",
                    help="station file of a real stage for the `stage` fixture (default: $STAGERIG_STATION, "
                         "else the simulated stage)")
    group.addoption("--stagerig-seed", type=int, default=0, metavar="N",
                    help="seed of the simulated stage (default 0)")


def pytest_configure(config: pytest.Config) -> None:
    """A station file that cannot be used is one line and pytest's usage error, before any test runs."""
    path = config.getoption("--stagerig-station", None)
    if path:
        from .station import Station, StationError

        try:
            config.stash[_station_key] = Station.load(path)
        except StationError as err:
            raise pytest.UsageError(f"--stagerig-station: {err}") from None


@pytest.fixture(scope="session")
def stagerig_station(pytestconfig: pytest.Config) -> Station:
    """The station of this session: the one of --stagerig-station, or the simulated stage."""
    from .station import Station

    return pytestconfig.stash.get(_station_key, None) or Station()


@pytest.fixture(scope="session")
def stagerig_connection(stagerig_station: Station, pytestconfig: pytest.Config,
                        tmp_path_factory: pytest.TempPathFactory) -> Iterator[Connection]:
    """One connection to the stage for the session (for the simulated stage: one plant-sim
    process, its log in the session's temporary folder). Free running: a user's test may
    poll the stage (lockstep runs it only while the rig waits on it)."""
    from .connection import Connection

    with Connection(stagerig_station, pytestconfig.getoption("--stagerig-seed"), tmp_path_factory.mktemp("stagerig"),
                    "test", can_log=False, lockstep=False) as conn:
        yield conn


def known_state(conn: Connection) -> None:
    """Every axis cleared (out of FAULT, ESTOP or OPEN_LOOP, a move under way ended), on the
    power-up controller with the station's gains and profile, then moved to 0 mm and
    settled (its MOVE_DONE); the telemetry rate the reference sensor needs. What this does
    not undo stays for the next test: a SET_ZERO, or gains the station file does not set."""
    from drivers.protocol import AXES
    from test_plans.options import send_settings

    client = conn.client
    conn.check()  # a stage that died in an earlier test is reported, not moved
    client.set_telemetry_rate(TELEMETRY_DIVIDER)
    for axis in AXES:
        client.clear(axis)
    send_settings(client, AXES, KNOWN_CONTROLLER, conn.station.controller)
    for axis in AXES:
        client.move_and_wait(axis, 0.0)


@pytest.fixture
def stage(stagerig_connection: Connection) -> Connection:
    """The session's connection to the stage, brought to a known state for this test
    (`known_state`): .client (drivers.StageClient), .reference (the reference sensor),
    .telemetry (drivers.TelemetryReader), .station. Function-scoped: each test gets the stage as `known_state`
    leaves it, whatever the test before did with it."""
    known_state(stagerig_connection)
    return stagerig_connection
