"""The `rig` console script as a user runs it: a SIGTERM at any moment of start-up is
one line and exit 130, never a silent death. Each case signals at a moment the test sees the
process reach, never after a wall-clock delay (python alone can take 100 ms to start)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # every test here starts a simulator process or runs the rig

RIG = Path(sys.executable).with_name("rig")


def catches_sigterm(pid: int) -> bool:
    """Whether process `pid` has a SIGTERM handler of its own (Linux: the SigCgt mask in /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


# the moments of start-up, each a sign the test can see: rig's first handler is in place (python
# is running rig.entry, or rig.cli as __main__, and the heavy imports are under way); the run has
# begun to start its simulator
START_UP = {"importing": lambda proc, out: catches_sigterm(proc.pid),
            "starting plant-sim": lambda proc, out: (out / "plant-sim.log").exists()}


@pytest.mark.skipif(not RIG.exists(), reason="the rig console script is not installed beside this python")
@pytest.mark.parametrize("command", [[str(RIG)], [sys.executable, "-m", "rig.cli"]], ids=["rig", "python -m rig.cli"])
@pytest.mark.parametrize("moment", list(START_UP))
def test_sigterm_during_start_up_is_one_line_and_exit_130(tmp_path, command, moment):
    out = tmp_path / "run"
    proc = subprocess.Popen([*command, "run", "random", "-o", "count=2", "--rerun", "off", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not START_UP[moment](proc, out):  # no event to wait on: poll what the process shows
        assert proc.poll() is None and time.monotonic() < deadline, f"rig never got to {moment}"
        time.sleep(0.001)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, stderr[-2000:])
    assert "Traceback" not in stderr + stdout
    assert [line for line in stderr.splitlines() if "terminated (SIGTERM)" in line] == [stderr.splitlines()[0]]


@pytest.mark.parametrize("module, light_of", [
    ("rig.cli", ("numba", "plant_sim.model")),  # `rig --help`, `rig report`, a real station's run
    ("plant_sim", ("numba",)), ("plant_sim.bench.sim_protocol", ("numba",)), ("plant_sim.model.params", ("numba",)),
])
def test_importing_it_loads_no_numba(module, light_of):
    code = (f"import sys, {module}; loaded = [m for m in sys.modules if m == 'numba' or m.startswith('numba.')"
            f" or m.startswith({light_of!r})]; assert not loaded, loaded")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_signal_outside_a_run_is_one_line_and_exit_130(monkeypatch, capsys, signal_name):
    from rig import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt() if signal_name == "SIGINT" else cli.Terminated("terminated (SIGTERM)")

    monkeypatch.setattr(cli, "installed_plans", interrupted)
    with pytest.raises(SystemExit) as stop:
        cli.main(["plans"])
    assert stop.value.code == 130
    out = capsys.readouterr().err.strip().splitlines()
    assert out == ["rig: interrupted" if signal_name == "SIGINT" else "rig: terminated (SIGTERM)"]
