"""The stage's UART debug port on a pseudo-tty: trace rows -> telemetry frames
(drivers/protocol/telemetry.py) -> non-blocking writes.

Frames the host does not take are dropped and counted (their sequence numbers show
the gap). In `max` speed the server waits for a reader that is taking frames once the
backlog passes a high-water mark (a pty takes only ~4 KiB at a time, so a backlog is
normal), but not for long: one that took nothing for `grace_s` (1 s: a host busy with other
work pauses its reader for tenths of a second) is taken as gone.
"""

from __future__ import annotations

from drivers.protocol import AXES
from drivers.protocol.telemetry import encode_frames, wire_dtype

from .pty_port import PtyPort


class TelemetryPort:
    def __init__(self, axes=AXES, grace_s: float = 1.0):
        self.axes = tuple(axes)
        self.port = PtyPort(backlog_limit=1 << 20)
        self.high_water = self.port.backlog_limit // 4
        self.frame_size = wire_dtype(self.axes).itemsize
        self.grace_s = grace_s
        self.seq = 0  # of the next frame
        self._taken_at = float("-inf")  # when the reader last took bytes

    @property
    def path(self) -> str:
        return self.port.path

    @property
    def dropped_frames(self) -> int:
        return self.port.dropped_units

    def send(self, columns: dict, now: float) -> None:
        """Frames for these trace rows to the pty, after what waits in the backlog."""
        n = len(columns["tick"])
        if not n:
            return
        data = encode_frames(columns, self.seq, self.axes)
        self.seq = (self.seq + n) & 0xFFFFFFFF
        if self.port.write(data, self.frame_size):
            self._taken_at = now

    def flush(self, now: float) -> None:
        """Hand the backlog to the pty, as far as it takes it."""
        if self.port.flush():
            self._taken_at = now

    @property
    def backlog(self) -> int:
        """Bytes waiting for the pty to take them."""
        return len(self.port.backlog)

    def discard(self) -> None:
        """Drop what waits in the backlog (the stage it came from was reset)."""
        self.port.backlog.clear()

    def holding(self, now: float) -> bool:
        """True while the backlog is past its high-water mark and the reader is taking it."""
        self.flush(now)
        return len(self.port.backlog) > self.high_water and now - self._taken_at < self.grace_s

    def close(self) -> None:
        self.port.close()


__all__ = ["TelemetryPort"]
