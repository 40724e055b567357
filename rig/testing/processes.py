"""`rig` and `plant-sim` as the user runs them: subprocesses (`python -m rig.cli`,
`python -m plant_sim.bench.cli`, so no installed entry point is needed), and the pid a run
recorded for the plant-sim it started (the one process a test may kill: never one found
by a name pattern, which can be another run's)."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

from ..simulator import ENDPOINTS_PREFIX
from .results import rows_written
from .waiting import wait_for

ROOT = Path(__file__).resolve().parents[2]  # the folder holding the packages (the checkout, when editable)
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def run_rig(*args: str, timeout_s: float = 600, **kwargs) -> subprocess.CompletedProcess:
    """`rig ARGS...` to its end; its exit code and output (text)."""
    return subprocess.run([sys.executable, "-m", "rig.cli", *map(str, args)], env=ENV, cwd=ROOT, text=True,
                          capture_output=True, timeout=timeout_s, **kwargs)


def start_rig(*args: str) -> subprocess.Popen:
    """`rig ARGS...` started, its stdout and stderr on pipes."""
    return subprocess.Popen([sys.executable, "-m", "rig.cli", *map(str, args)], env=ENV, cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGTERM (after a SIGCONT, should it be stopped), then SIGKILL if it is still there."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGCONT)
    proc.terminate()
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


@contextlib.contextmanager
def plant_sim_process(*args: str, timeout_s: float = 120.0, check_exit: bool = True) -> Iterator[dict]:
    """plant-sim started with these options; yields its endpoints line (a dict, with its
    "pid"); stops it with SIGTERM. check_exit: it must then end with exit code 0."""
    proc = subprocess.Popen([sys.executable, "-m", "plant_sim.bench.cli", *args], stdout=subprocess.PIPE, text=True,
                            env=ENV, cwd=ROOT)
    assert proc.stdout is not None  # (stdout=PIPE)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
        line = proc.stdout.readline() if ready else ""
        if not line:
            raise RuntimeError(f"plant-sim {' '.join(args)} did not report its endpoints (exit code {proc.poll()})")
        endpoints = json.loads(line)
        if endpoints.get("pid") != proc.pid:
            raise RuntimeError(f"plant-sim reported pid {endpoints.get('pid')}, not its own {proc.pid}")
        yield endpoints
    finally:
        stop(proc)
    if check_exit and proc.returncode != 0:
        raise AssertionError(f"plant-sim exited with {proc.returncode}")


def wait_for_rows(proc: subprocess.Popen, out: Path, n: int, timeout_s: float = 120.0) -> None:
    """Until the rig `proc` has written n rows of results into the run folder `out`:
    AssertionError (with its output) should it end first, TimeoutError after timeout_s."""
    wait_for(lambda: rows_written(out) >= n or proc.poll() is not None, timeout_s, f"{n} rows of results",
             poll_s=0.02)
    if proc.poll() is not None:
        out_text, err_text = proc.communicate()
        raise AssertionError(f"the rig ended (exit code {proc.returncode}) before {n} rows:\n{out_text}{err_text}")


def recorded_plant_sim_pid(run_dir: Path) -> int | None:
    """The pid of the plant-sim the rig started for the run in `run_dir` (the last session's),
    from the endpoints line the rig copies into the run's plant-sim.log; None before it has."""
    try:
        text = (Path(run_dir) / "plant-sim.log").read_text()
    except OSError:
        return None
    for line in reversed(text.splitlines()):
        if line.startswith(ENDPOINTS_PREFIX):
            with contextlib.suppress(ValueError, KeyError, TypeError):
                return int(json.loads(line[len(ENDPOINTS_PREFIX):])["pid"])
    return None

