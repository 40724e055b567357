"""The suite's own fixtures; the helpers are in rig.testing (tests import them from there).

Every test that starts a simulator process or runs the rig end to end is marked `e2e`
(`pytest -m "not e2e"` gives the quick feedback); an unmarked test that starts one fails."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest
import serial

pytest.register_assert_rewrite("rig.testing")  # its asserts (same_results, ...) explain themselves too

from drivers import TelemetryReader  # noqa: E402
from rig.testing import plant_sim_process  # noqa: E402  (after the rewrite hook)

pytest_plugins = ["pytester"]  # for testing the stagerig pytest plugin

# A shell starts a background job with SIGINT ignored, and every rig the tests start would
# inherit that and run on through the Ctrl-C a test sends it: give them the default back.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

OUR_PROCESSES = ("rig.cli", "plant_sim.bench.cli", "bin/rig", "bin/plant-sim")


@pytest.fixture
def telemetry_pty():
    """(a TelemetryReader on a pseudo-tty, the fd its bytes are written to)."""
    master, slave = os.openpty()
    reader = TelemetryReader(serial.Serial(os.ttyname(slave)))
    try:
        yield reader, master
    finally:
        reader.close()
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture(scope="module")
def slcan_sim():
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "2", "--speed", "max", "--seed", "0") as endpoints:
        yield endpoints


@pytest.fixture(autouse=True)
def e2e_marker_is_honest(request, monkeypatch):
    """A test not marked e2e may not start a rig or plant-sim process (directly, or through
    an in-process rig run): it would make `-m "not e2e"` slow."""
    if request.node.get_closest_marker("e2e"):
        return
    popen_init = subprocess.Popen.__init__

    def refuse_ours(self, args, *more, **kwargs):
        command = " ".join(map(str, args)) if isinstance(args, (list, tuple)) else str(args)
        if any(name in command for name in OUR_PROCESSES):
            raise AssertionError(f"{request.node.nodeid} starts `{command[:80]}`: mark it @pytest.mark.e2e")
        popen_init(self, args, *more, **kwargs)

    monkeypatch.setattr(subprocess.Popen, "__init__", refuse_ours)


VCAN_TESTS = Path(__file__).with_name("test_vcan.py")


def pytest_collection_modifyitems(items):
    """CI's qemu guest runs `-m vcan tests/test_vcan.py` alone (collecting the suite costs minutes
    there): a vcan test anywhere else, or a test in that file without the mark, would never run."""
    for item in items:
        marked, there = item.get_closest_marker("vcan") is not None, Path(item.path) == VCAN_TESTS
        if marked != there:
            raise pytest.UsageError(f"{item.nodeid}: " + ("vcan tests live in tests/test_vcan.py, the one file CI's "
                                    "guest runs" if marked else "every test in tests/test_vcan.py is marked vcan "
                                    "(the guest runs only those)"))
