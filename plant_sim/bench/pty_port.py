"""A pseudo-tty that a host opens like a USB serial device (`path`, e.g. /dev/pts/5),
with the simulator on the master end: raw, non-blocking.

Writes never block: what the pty cannot take waits in a small backlog, and what does
not fit there either is dropped in whole units (telemetry frames, slcan lines) and
counted, so the stream stays framed for the reader.
"""

from __future__ import annotations

import os
import tty


class PtyPort:
    def __init__(self, backlog_limit: int = 1 << 16):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation before the host sets its own mode
        self.path = os.ttyname(self._slave)  # ours stays open: the path lives as long as we do
        os.set_blocking(self.master, False)
        self.backlog_limit = backlog_limit
        self.backlog = bytearray()  # bytes the pty has not taken yet (deleting from its front is cheap)
        self.dropped_units = 0

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            return os.read(self.master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO while no one has the other end open
            return b""

    def _write_some(self, data: bytes | bytearray) -> int:
        try:
            return os.write(self.master, data)
        except (BlockingIOError, InterruptedError):
            return 0

    def flush(self) -> int:
        """Hand the backlog to the pty as far as it takes it; returns the bytes it took."""
        if not self.backlog:
            return 0
        n = self._write_some(self.backlog)
        del self.backlog[:n]
        return n

    def write(self, data: bytes, unit: int | None = None) -> int:
        """Write `data`, made of units of `unit` bytes (one unit if None); returns the
        bytes the pty took now."""
        unit = unit or len(data)
        taken = self.flush()
        if not self.backlog:
            n = self._write_some(data)
            taken += n
            data = data[n:]
        room = self.backlog_limit - len(self.backlog)
        keep = len(data) % unit + max(0, room - len(data) % unit) // unit * unit  # a started unit is always finished
        keep = min(len(data), keep)
        self.dropped_units += (len(data) - keep) // unit
        self.backlog += data[:keep]
        return taken

    def close(self) -> None:
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


__all__ = ["PtyPort"]
