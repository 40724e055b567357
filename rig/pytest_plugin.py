"""A pytest plugin for the users' own tests (installed with stagerig, loaded automatically):

    def test_lands_within_2um(stage):
        done = stage.client.move_and_wait("X", 5e-3)
        tick = done.tick + int(0.5 / 102e-6)
        assert abs(stage.reference.read("X", tick) - 5e-3) <= 2e-6

`stage` is a fresh simulated stage (a plant-sim process) per test by default, or the
real one of `pytest --station bench.toml` (or STAGERIG_STATION=bench.toml).
"""

from __future__ import annotations

import os

import pytest


def pytest_addoption(parser):
    group = parser.getgroup("stagerig")
    group.addoption("--station", default=os.environ.get("STAGERIG_STATION"),
                    help="station.toml of a real stage for the `stage` fixture (default: the simulated stage)")
    group.addoption("--stage-seed", type=int, default=0, help="seed of the simulated stage")


@pytest.fixture
def stage(request, tmp_path):
    """A connection to a stage: .client (drivers.StageClient), .reference (reference sensor), .telemetry (drivers.TelemetryReader)."""
    from .connection import Connection
    from .station import Station

    path = request.config.getoption("--station")
    station = Station.load(path) if path else Station()
    # free running: a user's test may poll the stage (lockstep runs it only while the rig waits on it)
    with Connection(station, request.config.getoption("--stage-seed"), tmp_path, "test", can_log=False,
                    lockstep=False) as conn:
        conn.client.set_telemetry_rate(98)
        yield conn
