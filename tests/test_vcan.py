"""The drivers and the rig against plant-sim on real SocketCAN (vcan0). Skipped where the kernel
has no vcan0, unless STAGERIG_REQUIRE_VCAN=1 (CI's qemu guest), where that is a failure.
Every vcan test lives in this file: it is the one file CI's guest collects (conftest checks)."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest

from drivers import StageClient
from rig.testing import plant_sim_process, run_rig
from tests.test_determinism import run_on_the_virtual_bus, same_bytes

pytestmark = pytest.mark.e2e  # every test here starts a simulator process or runs the rig


def vcan0_up() -> bool:
    if not hasattr(socket, "AF_CAN") or not Path("/sys/class/net/vcan0").exists():
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind(("vcan0",))
    except OSError:
        return False
    return True


@pytest.fixture(autouse=True)
def vcan0():
    """Every test here needs vcan0: skipped without it, failed if STAGERIG_REQUIRE_VCAN=1 (CI's guest)."""
    if not vcan0_up():
        if os.environ.get("STAGERIG_REQUIRE_VCAN") == "1":
            pytest.fail("STAGERIG_REQUIRE_VCAN=1 but vcan0 is not up")
        pytest.skip("no vcan0 on this kernel")


@pytest.mark.vcan
def test_move_both_axes_over_vcan0():
    with plant_sim_process("--transport", "socketcan", "--channel", "vcan0", "--speed", "max", timeout_s=600) as endpoints:
        assert endpoints["can"] == ["vcan0"]
        with StageClient.open(interface="socketcan", channel="vcan0") as client:
            client.timeout = 10.0  # code in the CI's emulated guest runs 15-50x slower
            assert client.ping() > 0
            client.move("X", 3e-3)
            client.move("Y", -2e-3)
            x, y = client.wait_done("X", 300), client.wait_done("Y", 300)
            assert abs(x.position_m - 3e-3) < 3e-6 and abs(y.position_m + 2e-3) < 3e-6
            assert client.status("X").rejected_frames == 0


@pytest.mark.vcan
def test_the_rig_picks_vcan0_and_gives_the_same_bytes_as_the_virtual_bus(tmp_path):
    from rig.simulator import best_transport

    assert best_transport() == "socketcan"
    # small: code in the CI's emulated guest runs 15-50x slower
    out = tmp_path / "vcan"
    done = run_rig("run", "random", "-o", "count=4", "--controller", "smc-ft", "--seed", "3", "--rerun", "off",
                   "--out", str(out), timeout_s=900)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controllers"]["smc-ft"]["X"]["n"] == 4 and summary["verdict"] == "pass"
    assert same_bytes(run_on_the_virtual_bus(tmp_path / "virtual", count=4, controllers=("smc-ft",)), out)
