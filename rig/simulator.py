"""Start and stop the simulated stage (`plant-sim`) on the best transport the machine has:
SocketCAN vcan0 when it is up and no other run holds it, else slcan over pseudo-ttys
(python-can's stock slcan interface talks to it as to a CANable).

Two simulated stages on one bus would both answer every command, so a run claims its
vcan channel with an exclusive lock file (`ChannelLock`) held for the run; a second run
falls back to slcan. plant-sim is started with --exit-with-parent: it ends when the rig
does, however the rig ends.
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TextIO

from .errors import SimulatorError, SimulatorNotStarted

STOP_WAIT_S = 5.0  # for plant-sim to end on SIGTERM before it is killed
# for plant-sim to report its endpoints (it loads numpy, numba's kernels, cantools). A first start compiles
# the kernels (about 35 s of one idle core here; both of a side-by-side run's plant-sims at once, on a busy
# machine, took over 120 s): a machine that runs Python many times slower (CI's emulated vcan guest)
# sets $STAGERIG_SIMULATOR_START_S
START_S = float(os.environ.get("STAGERIG_SIMULATOR_START_S", "300"))
ENDPOINTS_PREFIX = "plant-sim endpoints: "  # its endpoints line (with its pid), copied into its log


def _process_state(pid: int) -> str:
    """The state letter of /proc/PID/stat (R, S, T = stopped, Z, ...), or '' if unknown."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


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


def plant_sim_refuses(args) -> str | None:
    """Why plant-sim would not start with these extra arguments (one line), or None; asked before a
    run makes its folder (plant-sim's own check, imported only when there are arguments to check)."""
    if not args:
        return None
    from plant_sim.bench.cli import check_arguments

    why = check_arguments(list(args))
    return f"plant-sim would refuse {' '.join(args)}: {why}" if why else None


def simulated_params_version(stage: str | None) -> str:
    """The parameters version of the stage plant-sim simulates (`--stage`, None: dc), as its endpoints say."""
    if stage == "stepper":
        from plant_sim.model.stepper_params import STEPPER_PARAMS_VERSION

        return STEPPER_PARAMS_VERSION
    from plant_sim.model import PARAMS_VERSION

    return PARAMS_VERSION


def params_inlined(args) -> tuple[str, ...]:
    """The plant-sim arguments with each `--params-json FILE` replaced by the file's text, so that
    run.json records the parameters themselves: a resume after the file was edited runs the same stage."""
    args, out = list(args), []
    while args:
        arg = args.pop(0)
        name, eq, value = arg.partition("=")
        if name != "--params-json" or not (eq or args):
            out.append(arg)
            continue
        value = value if eq else args.pop(0)
        if not value.lstrip().startswith("{"):  # a file (plant_sim_refuses has read it once already)
            value = json.dumps(json.loads(Path(value).read_text()), separators=(",", ":"))
        out += ["--params-json", value]
    return tuple(out)


class ChannelLock:
    """An exclusive claim on one SocketCAN channel by one run (flock on a file in the temp
    folder: it goes with the processes holding it, however they end)."""

    def __init__(self, channel: str, folder: Path | None = None):
        self.channel = channel
        self.path = Path(folder or tempfile.gettempdir()) / f"stagerig-{channel}.lock"
        self._file: TextIO | None = None

    def acquire(self) -> bool:
        """True if this run now holds the channel; False if another one does."""
        if self._file is not None:
            return True
        try:
            file = open(self.path, "a+")  # noqa: SIM115 (held open for the run: the open file is the lock)
        except OSError:  # another user's lock file: theirs
            return False
        try:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            file.close()
            return False
        file.truncate(0)
        file.write(f"{os.getpid()}\n")
        file.flush()
        self._file = file
        return True

    def holder(self) -> str:
        """Who holds it, for a message."""
        try:
            return f"pid {int(self.path.read_text().split()[0])}"
        except (OSError, ValueError, IndexError):
            return "another run"

    def fileno(self) -> int:
        if self._file is None:
            raise ValueError(f"{self.channel} is not held")
        return self._file.fileno()

    @property
    def held(self) -> bool:
        return self._file is not None

    def release(self) -> None:
        if self._file is not None:
            self._file.close()  # closing the last descriptor of it drops the lock
            self._file = None


def best_transport(channel: str = "vcan0") -> str:
    """socketcan if `channel` is up and no run holds it now, else slcan (a look only:
    SimulatorProcess claims it)."""
    if not vcan_available(channel):
        return "slcan"
    lock = ChannelLock(channel)
    try:
        return "socketcan" if lock.acquire() else "slcan"
    finally:
        lock.release()


class SimulatorProcess:
    """A `plant-sim` process; its endpoints once started (see plant_sim.bench.cli)."""

    def __init__(self, seed: int = 0, transport: str | None = None, speed: str = "max", extra_args=(),
                 log_path: Path | None = None, channel: str = "vcan0"):
        self.seed, self.speed, self.channel = seed, speed, channel
        self.log_path = Path(log_path) if log_path else Path(tempfile.mkstemp(prefix="plant-sim-", suffix=".log")[1])
        self.transport = transport  # None: the best one free when started
        self.extra_args = tuple(extra_args)
        self.process: subprocess.Popen | None = None
        self.endpoints: dict = {}
        self.lock = ChannelLock(channel)
        self.killed = False  # by stop(), because it did not end on SIGTERM
        self.state_when_stopped = ""  # its /proc state letter when stop() began (T: stopped, SIGSTOP)

    def claim_transport(self) -> str:
        """The transport start() uses: the one asked for, else socketcan where the vcan is up and
        free (claiming the channel for this run), else slcan. SimulatorError: the socketcan asked
        for is another run's."""
        if self.transport not in (None, "socketcan"):
            return self.transport
        if self.transport is None and not vcan_available(self.channel):
            return "slcan"
        if self.lock.acquire():
            return "socketcan"
        if self.transport is None:
            return "slcan"  # another run has the vcan: a bus of our own over slcan instead
        raise SimulatorNotStarted(f"{self.channel} is in use by another simulated run ({self.lock.holder()}): "
                             "two stages on one bus would both answer every command")

    def start(self, timeout_s: float = START_S) -> SimulatorProcess:
        self.transport = self.claim_transport()
        # -P: not the plant_sim of the current folder (another checkout's stage under this rig's name)
        cmd = [sys.executable, "-P", "-m", "plant_sim.bench.cli", "--transport", self.transport, "--seed", str(self.seed),
               "--speed", self.speed, f"--exit-with-parent={os.getpid()}", *self.extra_args]
        if self.transport == "socketcan":
            cmd += ["--channel", self.channel]
        try:
            with open(self.log_path, "a") as log:  # a file, not a pipe: nobody has to drain it
                # plant-sim shares the lock's descriptor: the channel stays claimed until both have ended
                fds = (self.lock.fileno(),) if self.lock.held else ()
                self.process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True, pass_fds=fds)
            line = self._first_line(self.process, timeout_s)
            try:
                self.endpoints = json.loads(line)
            except json.JSONDecodeError:
                raise SimulatorNotStarted(f"plant-sim printed {line!r} instead of its endpoints") from None
            with open(self.log_path, "a") as log:
                log.write(ENDPOINTS_PREFIX + line)  # so whoever must kill it (a test) kills this one
        except BaseException:
            self.stop()  # and let the channel go
            raise
        return self

    def _first_line(self, process: subprocess.Popen[str], timeout_s: float) -> str:
        stdout = process.stdout
        assert stdout is not None  # started with stdout=PIPE
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([stdout], [], [], 0.2)
            if ready:
                line = stdout.readline()
                if line.strip():
                    return line
            if process.poll() is not None:
                said = [line for line in self.log_tail().splitlines() if line.strip()]
                raise SimulatorNotStarted(f"plant-sim exited with code {process.returncode} before it was ready"
                                     f"{': ' + said[-1].strip() if said else ''} (its log: {self.log_path})")
        raise SimulatorNotStarted(f"plant-sim did not report its endpoints within {timeout_s:.0f} s "
                                  f"(STAGERIG_SIMULATOR_START_S allows it longer; its log: {self.log_path})")

    def log_tail(self, chars: int = 2000) -> str:
        try:
            return self.log_path.read_text()[-chars:]
        except OSError:
            return ""

    def can_config(self) -> dict:
        """Arguments for can.Bus(...) to reach the simulated stage."""
        if self.transport == "socketcan":
            return {"interface": "socketcan", "channel": self.channel}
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
        name = f"the simulated stage (plant-sim, pid {self.process.pid})"
        if self.killed:
            how = "was stopped (SIGSTOP)" if self.state_when_stopped == "T" else "was alive"
            return f"{name} {how} and did not end on SIGTERM within {STOP_WAIT_S:g} s, so the rig killed it"
        how = f"killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        said = [line.strip() for line in self.log_tail().splitlines() if line.strip()]
        return f"{name} {how}" + (f" ({said[-1]})" if code > 0 and said else "")

    @property
    def died(self) -> bool:
        """Whether it ended by itself (or by someone else's signal), not by our stop()."""
        if self.process is None or self.process.poll() is None or self.killed:
            return False
        return self.process.returncode not in (0, -signal.SIGTERM)

    def stop(self) -> None:
        try:
            if self.process is None or self.process.poll() is not None:
                return
            self.state_when_stopped = _process_state(self.process.pid)
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                self.killed = True
                self.process.kill()
                self.process.wait(5)
        finally:
            self.lock.release()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()



__all__ = ["ChannelLock", "SimulatorError", "SimulatorNotStarted", "SimulatorProcess", "best_transport", "vcan_available"]
