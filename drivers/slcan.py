"""python-can's slcan bus with a reader that takes what the port holds at once.

The stock reader (can.interfaces.slcan.slcanBus._read) reads one byte per pyserial call
and polls the port every `timeout` (1 ms): per frame some 25 select+read pairs, and a
thousand wake-ups a second while the stage is quiet. In the rig's lockstep runs, with a
frame exchanged every few hundred microseconds, that was the busiest thread of the rig
(benchmarks/plans.py). This one reads everything waiting in one call, splits it into
slcan lines, and sleeps in select() until a byte comes or the wait is over. Frames,
errors and everything else are python-can's.
"""

from __future__ import annotations

import os
import select

import can
import serial
from can.exceptions import error_check
from can.interfaces.slcan import slcanBus

from .port_read import read_now


class SlcanBus(slcanBus):
    _lines: list[str] | None = None  # while send_all collects them

    def send_all(self, msgs: list[can.Message], timeout: float | None = None) -> None:
        """Several frames in one write: one wake-up of the adapter, and one batch it answers, not one each."""
        self._lines = []
        try:
            for msg in msgs:
                self.send(msg, timeout)
            lines = self._lines
        finally:
            self._lines = None
        if lines:
            self._write(self.LINE_TERMINATOR.decode().join(lines))

    def _write(self, string: str) -> None:
        """One slcan line out (kept for one write while send_all collects them). pyserial's write
        waits in select() for the port to be writable again after every write (with no write
        timeout), ~0.1 ms a frame on a pty; this writes and waits only when the port took less
        than the whole line."""
        if self._lines is not None:
            self._lines.append(string)
            return
        port = self.serialPortOrig
        if not hasattr(port, "fileno"):
            return super()._write(string)
        data = memoryview(string.encode() + self.LINE_TERMINATOR)
        timeout = serial.Timeout(port.write_timeout)
        with error_check("Could not write to serial device"):
            while data:
                try:
                    data = data[os.write(port.fileno(), data):]
                except BlockingIOError:
                    pass
                if data:
                    if timeout.expired():
                        raise serial.SerialTimeoutException("Write timeout")
                    select.select([], [port.fileno()], [], timeout.time_left())
            port.flush()

    def _read(self, timeout: float | None) -> str | None:
        """The next slcan line (up to and including its CR or BEL), or None after `timeout` s."""
        if not hasattr(self.serialPortOrig, "fileno"):  # a pyserial URL with no file descriptor
            return super()._read(timeout)
        with error_check("Could not read from serial device"):
            return self._read_line(timeout)

    def _read_line(self, timeout: float | None) -> str | None:
        deadline = serial.Timeout(timeout)
        port = self.serialPortOrig
        while True:
            ends = [i for i in (self._buffer.find(self._OK), self._buffer.find(self._ERROR)) if i >= 0]
            if ends:
                end = min(ends) + 1
                line = self._buffer[:end].decode()
                del self._buffer[:end]
                return line
            left = deadline.time_left() if timeout is not None else None
            ready, _, _ = select.select([port.fileno()], [], [], None if left is None else max(0.0, left))
            if ready:
                self._buffer.extend(read_now(port, ready=True))
            elif left is not None and left <= 0:
                return None


__all__ = ["SlcanBus"]
