"""Start and stop the simulated stage (`plant-sim`) on the best transport the machine has:
SocketCAN vcan0 when it is up, else slcan over pseudo-ttys (python-can's stock slcan
interface talks to it as to a CANable)."""

from __future__ import annotations

import json
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


class SimulatorError(RuntimeError):
    pass


def vcan_available(channel: str = "vcan0") -> bool:
    """True when the kernel has SocketCAN and `channel` is up."""
    if not hasattr(socket, "AF_CAN"):
        return False
    state = Path(f"/sys/class/net/{channel}/operstate")
    if not state.exists() or (state.read_text().strip() not in ("up", "unknown")):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((channel,))
    except OSError:
        return False
    return True


def best_transport() -> str:
    return "socketcan" if vcan_available() else "slcan"


class SimulatedStage:
    """A `plant-sim` process; its endpoints once started (see plant_sim.cli)."""

    def __init__(self, seed: int = 0, transport: str | None = None, speed: str = "max", extra_args=(),
                 log_path: Path | None = None):
        self.seed, self.speed = seed, speed
        self.log_path = Path(log_path) if log_path else Path(tempfile.mkstemp(prefix="plant-sim-", suffix=".log")[1])
        self.transport = transport or best_transport()
        self.extra_args = tuple(extra_args)
        self.process: subprocess.Popen | None = None
        self.endpoints: dict = {}

    def start(self, timeout_s: float = 120.0) -> "SimulatedStage":
        cmd = [sys.executable, "-m", "plant_sim.cli", "--transport", self.transport, "--seed", str(self.seed),
               "--speed", self.speed, *self.extra_args]
        if self.transport == "socketcan":
            cmd += ["--channel", "vcan0"]
        with open(self.log_path, "a") as log:  # a file, not a pipe: nobody has to drain it
            self.process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
        line = self._first_line(timeout_s)
        try:
            self.endpoints = json.loads(line)
        except json.JSONDecodeError:
            self.stop()
            raise SimulatorError(f"plant-sim printed {line!r} instead of its endpoints") from None
        return self

    def _first_line(self, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.process.stdout], [], [], 0.2)
            if ready:
                line = self.process.stdout.readline()
                if line.strip():
                    return line
            if self.process.poll() is not None:
                raise SimulatorError(f"plant-sim exited with code {self.process.returncode} before it was ready:\n"
                                     f"{self.log_tail()}")
        self.stop()
        raise SimulatorError(f"plant-sim did not report its endpoints within {timeout_s:.0f} s")

    def log_tail(self, chars: int = 2000) -> str:
        try:
            return self.log_path.read_text()[-chars:]
        except OSError:
            return ""

    def can_config(self) -> dict:
        """Arguments for can.Bus(...) to reach the simulated stage."""
        if self.transport == "socketcan":
            return {"interface": "socketcan", "channel": "vcan0"}
        # a pty needs none of the 2 s python-can waits for a USB adapter to wake up
        return {"interface": "slcan", "channel": self.endpoints["can"][0], "bitrate": 1_000_000, "sleep_after_open": 0}

    @property
    def telemetry_port(self) -> str:
        return self.endpoints["telemetry"]

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def death_note(self) -> str:
        """What happened to it, for an error message."""
        if self.process is None:
            return "the simulated stage was never started"
        code = self.process.poll()
        if code is None:
            return "the simulated stage is running"
        how = f"killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        return f"the simulated stage (plant-sim, pid {self.process.pid}) {how}"

    def stop(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()



__all__ = ["SimulatedStage", "SimulatorError", "best_transport", "vcan_available"]
