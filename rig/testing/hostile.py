"""The hostile lab: attacks on a real `rig run` (a subprocess against a plant-sim on slcan
pseudo-ttys, as a user would point the rig at a bench with a station file), and the judge of
what the rig did. Used by benchmarks/faults.py (the campaign table) and benchmarks/repro/.

Each attack returns an `Outcome`: whether the rig survived (a right verdict, or one clear
line and the documented exit code), gave a silent wrong result (a verdict whose rows differ
from the clean run's, without saying why), hung (> 60 s past the attack), printed a
traceback, or lost results it had already written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import subprocess
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import can
import pandas as pd

from drivers import protocol

from .processes import plant_sim_process, start_rig
from .results import rows_written
from .waiting import wait_for

__all__ = ["HANG_S", "PLAN", "Intruder", "Outcome", "TelemetryTap", "bench", "differs", "finish", "judge",
           "last_line", "rows_written", "start_rig", "station_file", "tempdir", "wait_rows"]

DB = protocol.DATABASE
HANG_S = 60.0
PLAN = ("random", "--controller", "smc-ft", "--seed", "1", "--rerun", "off")


@dataclasses.dataclass
class Outcome:
    attack_class: str
    name: str
    rc: int | None
    last_line: str
    silent_wrong: bool = False
    hang: bool = False
    traceback: bool = False
    lost: int = 0
    wrong_exit: bool = False  # an exit code the README does not give for this case (no wrong verdict)
    note: str = ""

    @property
    def survived(self) -> bool:
        return not (self.silent_wrong or self.hang or self.traceback or self.lost or self.wrong_exit)


# --- a bench: plant-sim on two slcan ports (the rig on one, the intruder on the other) -------

@contextlib.contextmanager
def bench(seed: int = int(PLAN[PLAN.index("--seed") + 1]), *extra: str) -> Iterator[dict]:
    """A plant-sim process (slcan, 2 ports, telemetry, --speed max) of PLAN's seed (a station that
    names it plant_sim = true is refused on any other); yields its endpoints."""
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "2", "--speed", "max", "--seed", str(seed),
                           *extra, check_exit=False) as endpoints:
        yield endpoints


def station_file(folder: Path, can_port: str, telemetry_port: str) -> Path:
    path = folder / "station.toml"
    path.write_text(f'name = "hostile"\n[can]\ninterface = "slcan"\nchannel = "{can_port}"\nbitrate = 1000000\n'
                    f'[can.options]\nsleep_after_open = 0\n[telemetry]\nport = "{telemetry_port}"\n'
                    f'baudrate = 3000000\n[reference]\nsource = "telemetry"\n')
    return path


def finish(proc: subprocess.Popen, timeout: float = HANG_S) -> tuple[int | None, str, bool]:
    """(exit code, all output, hung): a rig still running after timeout is killed (SIGKILL)."""
    try:
        out, err = proc.communicate(timeout=timeout)
        return proc.returncode, out + err, False
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return None, out + err, True


def last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1].strip()[:160] if lines else ""


def wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> bool:
    """Whether the rig `proc` has written n rows into `out` (False if it ended first, or timed out)."""
    with contextlib.suppress(TimeoutError):
        wait_for(lambda: rows_written(out) >= n or proc.poll() is not None, timeout, f"{n} rows", poll_s=0.02)
    return rows_written(out) >= n


def differs(out: Path, clean: pd.DataFrame) -> int:
    """Rows of this run that score a target differently from the clean run (pass changed), or
    that score a move which never got there (|error| > 100 um: stopped or aborted). A changed
    reading alone is no wrong result: another host's CLEAR, say, changes the controller's state
    and so the next settle, and the reading is still true."""
    try:
        got = pd.read_csv(out / "results.csv")
    except (OSError, pd.errors.EmptyDataError):
        return 0
    keys = ["controller", "axis", "index"]
    m = got.merge(clean, on=keys, suffixes=("", "_c"))
    return int(((m["pass"] != m["pass_c"]) | (m["error_um"].abs() > 100)).sum())


def judge(attack_class: str, name: str, out: Path, clean: pd.DataFrame | None, rc, text: str, hung: bool,
          rows_before: int = 0, warned: tuple[str, ...] = ()) -> Outcome:
    """A verdict (0/1) whose rows differ from the clean run's is silently wrong unless the rig
    said something (`warned`: words that show it noticed)."""
    wrong = 0 if clean is None or rc not in (0, 1) else differs(out, clean)
    noticed = any(w.lower() in text.lower() for w in warned)
    return Outcome(attack_class, name, rc, last_line(text), silent_wrong=bool(wrong) and not noticed, hang=hung,
                   traceback="Traceback (most recent call last)" in text,
                   lost=max(0, rows_before - rows_written(out)), note=f"{wrong} rows scored wrong" if wrong else "")


# --- the intruder: a second node on the bus ---------------------------------------------------

class Intruder:
    """A python-can node on the stage's bus; watches the traffic and forges frames."""

    def __init__(self, port: str):
        self.bus = can.Bus(interface="slcan", channel=port, sleep_after_open=0)
        self.last_tick = 0
        self.moves: list[dict] = []
        self.on_move = None
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.running = True
        self.reader.start()

    def _read(self) -> None:
        while self.running:
            try:
                msg = self.bus.recv(0.05)
            except can.CanError:
                return
            if msg is None or msg.is_extended_id:
                continue
            with contextlib.suppress(Exception):
                fields = protocol.decode(msg, scaling=True)[1]
                if "tick" in fields and msg.arbitration_id != 0xB0:
                    self.last_tick = int(fields["tick"])
                elif msg.arbitration_id == 0xB0:
                    self.last_tick = int(fields["tick"]) & 0xFFFFFFFF
                if msg.arbitration_id == 0x20:
                    self.moves.append(fields)
                    if self.on_move:
                        self.on_move(fields)

    def send(self, name: str, **signals) -> None:
        m = DB.get_message_by_name(name)
        self.bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode(signals, strict=False),
                                  is_extended_id=False))

    def close(self) -> None:
        self.running = False
        self.reader.join(1)
        self.bus.shutdown()


# --- a telemetry man-in-the-middle: the rig reads our pty, we read plant-sim's ----------------

class TelemetryTap:
    """Forwards plant-sim's telemetry pty to a pty of ours through `mangle(bytes) -> bytes`."""

    def __init__(self, source: str):
        import serial

        self.src = serial.Serial(source, 3_000_000, timeout=0.02)
        self.master, slave = os.openpty()
        import tty

        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave
        self.mangle = lambda data: data
        self.running = True
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        while self.running:
            data = self.src.read(4096)
            if data:
                data = self.mangle(data)
            if data:
                with contextlib.suppress(OSError):
                    os.write(self.master, data)

    def close(self) -> None:
        self.running = False
        self.thread.join(1)
        self.src.close()
        os.close(self.master)
        os.close(self._slave)


def tempdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="hostile-"))


# --- an slcan man-in-the-middle: the rig's adapter port is ours, we talk to plant-sim's -------

class SlcanProxy:
    """Forwards bytes between plant-sim's slcan pty and a pty of ours (the rig's adapter), each
    direction through its own `to_rig(bytes) -> bytes` / `to_stage(bytes) -> bytes`, and then
    through `write(fd, data)` (default: all at once; a slow adapter writes a few bytes at a time)."""

    def __init__(self, source: str):
        import tty

        self.src = os.open(source, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.src)
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave
        self.to_rig = lambda data: data
        self.to_stage = lambda data: data
        self.write = os.write
        self.running = True
        self.threads = [threading.Thread(target=self._pump, args=(self.src, self.master, "to_rig"), daemon=True),
                        threading.Thread(target=self._pump, args=(self.master, self.src, "to_stage"), daemon=True)]
        for t in self.threads:
            t.start()

    def _pump(self, src: int, dst: int, direction: str) -> None:
        import select

        while self.running:
            ready, _, _ = select.select([src], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(src, 4096)
            except OSError:
                return
            data = getattr(self, direction)(data)
            if data:
                with contextlib.suppress(OSError):
                    self.write(dst, data)

    def close(self) -> None:
        self.running = False
        for t in self.threads:
            t.join(1)
        for fd in (self.src, self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def dribble(max_bytes: int = 3, pause_s: float = 0.0005, seed: int = 0):
    """A `write` for SlcanProxy: the data in pieces of 1..max_bytes with a pause between."""
    import random
    import time

    rng = random.Random(seed)

    def write(fd: int, data: bytes) -> None:
        i = 0
        while i < len(data):
            n = rng.randint(1, max_bytes)
            os.write(fd, data[i:i + n])
            i += n
            time.sleep(pause_s)
    return write


# --- telemetry frames rewritten in flight (decoded, changed, encoded again with good CRCs) ----

def frame_mangle(change):
    """A TelemetryTap.mangle factory: the tap's bytes decoded into frames, `change(frames) ->
    frames` applied, the frames encoded again (seq kept, CRC recomputed): valid frames that lie."""
    import numpy as np

    from drivers.protocol.telemetry import TelemetryDecoder, crc16, encode_frames, frame_columns, wire_dtype

    def factory():
        decoder = TelemetryDecoder()

        def mangle(data: bytes) -> bytes:
            frames = change(decoder.feed(data))
            if not len(frames):
                return b""
            wire = np.frombuffer(encode_frames(frame_columns(frames), 0), wire_dtype()).copy()
            wire["seq"] = frames["seq"]
            wire["crc"] = crc16(wire.view(np.uint8).reshape(len(wire), wire.dtype.itemsize)[:, 2:-2])
            return wire.tobytes()
        return mangle
    return factory


def twin_frames(reference_offset_m: float, seq_offset: int = 0, tick_offset: int = 0):
    """A `change` for frame_mangle: after every frame a second one, as from a second stream on
    the same port: seq and tick shifted by the offsets (0: the same), the reference off by
    reference_offset_m."""
    import numpy as np

    def change(frames):
        if not len(frames):
            return frames
        twin = frames.copy()
        twin["seq"] = (twin["seq"].astype(np.int64) + seq_offset) & 0xFFFFFFFF
        twin["tick"] = twin["tick"] + tick_offset
        for axis in ("X", "Y"):
            twin[f"{axis}.reference"] += reference_offset_m
        both = np.empty(2 * len(frames), frames.dtype)
        both[0::2], both[1::2] = frames, twin
        return both
    return change
