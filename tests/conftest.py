"""A plant-sim process for the end-to-end tests (started as `python -m plant_sim.bench.cli`,
so the tests need no installed entry point)."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest

from drivers import StageClient
from plant_sim.bench.in_process import InProcessStage

ROOT = Path(__file__).resolve().parents[1]
pytest_plugins = ["pytester"]  # for testing the stagerig pytest plugin


@contextlib.contextmanager
def plant_sim(*args: str, timeout_s: float = 120.0):
    """Start plant-sim with these options; yields its endpoints; stops it with SIGTERM."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    proc = subprocess.Popen([sys.executable, "-m", "plant_sim.bench.cli", *args], stdout=subprocess.PIPE, text=True,
                            env=env, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
        line = proc.stdout.readline() if ready else ""
        if not line:
            raise RuntimeError(f"plant-sim {' '.join(args)} did not report its endpoints (exit code {proc.poll()})")
        endpoints = json.loads(line)
        assert endpoints["pid"] == proc.pid
        yield endpoints
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
    assert proc.returncode == 0, f"plant-sim exited with {proc.returncode}"


_virtual_channels = itertools.count()


@contextlib.contextmanager
def virtual_stage(name: str, seed: int = 0):
    """A simulated stage on a virtual channel of its own, a StageClient on it, and a second
    bus on the channel whose every frame a reader records: (sim, client, reader, bus)."""
    channel = f"{name}-{next(_virtual_channels)}"
    with InProcessStage(channel=channel, seed=seed) as sim:
        bus = can.Bus(interface="virtual", channel=channel)
        reader = can.BufferedReader()
        notifier = can.Notifier(bus, [reader], timeout=0.05)
        try:
            with StageClient.open(interface="virtual", channel=channel) as client:
                yield sim, client, reader, bus
        finally:
            notifier.stop()
            bus.shutdown()


@pytest.fixture(scope="module")
def slcan_sim():
    with plant_sim("--transport", "slcan", "--slcan-ports", "2", "--speed", "max", "--seed", "0") as endpoints:
        yield endpoints


ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def rig(*args, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], env=ENV, cwd=ROOT, text=True,
                          capture_output=True, timeout=600, **kwargs)


def same_results(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Same stage behaviour; the reference sensor's readings agree within its nm noise."""
    keys = ["controller", "axis", "index"]
    a, b = a.sort_values(keys).reset_index(drop=True), b.sort_values(keys).reset_index(drop=True)
    assert a[keys + ["target_mm", "encoder_mm", "settle_time_s", "fine_tune_loops", "pass"]].equals(
        b[keys + ["target_mm", "encoder_mm", "settle_time_s", "fine_tune_loops", "pass"]])
    assert np.abs(a["error_um"] - b["error_um"]).max() < 0.02


