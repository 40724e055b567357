"""The `rig` console script as a user runs it: a SIGTERM at any moment of start-up is
one line and exit 130, never a silent death."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # every test here starts a simulator process or runs the rig

RIG = Path(sys.executable).with_name("rig")


@pytest.mark.skipif(not RIG.exists(), reason="the rig console script is not installed beside this python")
@pytest.mark.parametrize("command", [[str(RIG)], [sys.executable, "-m", "rig.cli"]], ids=["rig", "python -m rig.cli"])
@pytest.mark.parametrize("delay_s", [0.05, 0.3, 0.8])
def test_sigterm_during_start_up_is_one_line_and_exit_130(tmp_path, command, delay_s):
    out = tmp_path / "run"
    proc = subprocess.Popen([*command, "run", "random", "-o", "count=2", "--rerun", "off", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, stderr[-2000:])
    assert "Traceback" not in stderr + stdout
    assert "terminated (SIGTERM)" in stderr


@pytest.mark.parametrize("module, light_of", [
    ("rig.cli", ("numba", "plant_sim.model")),  # `rig --help`, `rig report`, a real station's run
    ("plant_sim", ("numba",)), ("plant_sim.bench.sim_protocol", ("numba",)), ("plant_sim.model.params", ("numba",)),
])
def test_importing_it_loads_no_numba(module, light_of):
    code = (f"import sys, {module}; loaded = [m for m in sys.modules if m == 'numba' or m.startswith('numba.')"
            f" or m.startswith({light_of!r})]; assert not loaded, loaded")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
