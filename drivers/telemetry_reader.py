"""TelemetryReader: the stage's UART telemetry over pyserial, decoded into numpy batches
by a background thread.

    reader = TelemetryReader("/dev/ttyUSB0")
    batch = reader.read_batch(timeout=0.5)       # frames since the last read_batch
    frame = reader.sample_at(done.tick + 4902)   # the first frame at or after a stage tick
    frame["X.reference"]

The last `history_frames` frames are kept for sample_at, whoever reads the batches.

The stage clock only goes forward, so a frame whose tick does not lie between the frame
kept before it and the one after it (a tick far ahead, or back) is dropped and counted
(counters.ticks_rejected), however good its CRC. So each frame is given out once the next
one has come.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque

import numpy as np
import serial

from .errors import StageError, StageTimeout
from .protocol import AXES
from .protocol.telemetry import TelemetryCounters, TelemetryDecoder


class TelemetryReader:
    def __init__(self, port: str | serial.Serial, baudrate: int = 3_000_000, *, axes=AXES,
                 history_frames: int = 1 << 18):
        self.serial = port if isinstance(port, serial.Serial) else serial.Serial(port, baudrate)
        self.serial.timeout = 0.05  # so that close() can stop the reading thread
        self.serial.reset_input_buffer()
        self._decoder = TelemetryDecoder(axes)
        self.dtype = self._decoder.dtype
        self._history_frames = history_frames
        self._batches: deque[np.ndarray] = deque()  # the history, oldest first
        self._kept = 0  # frames in _batches
        self._first = 0  # index in the whole stream of the oldest frame kept
        self._cursor = 0  # stream index of the next frame read_batch returns
        self._dropped_tick = -1  # the last tick that fell out of the history
        self._held = np.zeros(0, self._decoder.dtype)  # the newest frame, until the next shows it fits
        self._last_tick = -1  # of the last frame given out
        self._ticks_rejected = 0
        self._changed = threading.Condition()
        self._error: Exception | None = None
        self._running = True
        self._thread = threading.Thread(target=self._read_forever, name="telemetry reader", daemon=True)
        self._thread.start()

    def _read_forever(self) -> None:
        try:
            while self._running:
                data = self.serial.read(1)  # waits for something to come (up to the timeout)
                if data:
                    data += self.serial.read(self.serial.in_waiting)  # ... then takes all of it
                    frames = self._in_order(self._decoder.feed(data))
                    if len(frames):
                        self._keep(frames)
        except (serial.SerialException, OSError, TypeError) as err:  # TypeError: pyserial on a closed port
            if self._running:
                with self._changed:
                    self._error = err
                    self._changed.notify_all()

    def _in_order(self, frames: np.ndarray) -> np.ndarray:
        """The frames whose ticks fit: each after the last given out, and before the next
        frame (unless that one is the misfit, back before the last given out)."""
        if not len(frames):
            return frames
        frames = np.concatenate([self._held, frames])
        ticks = frames["tick"]
        if ticks[0] > self._last_tick and np.all(np.diff(ticks) > 0):  # the common case, no per-frame Python
            self._held, out = frames[-1:], frames[:-1]
        else:
            keep, last = np.zeros(len(frames) - 1, bool), self._last_tick
            for i in range(len(frames) - 1):
                t, following = int(ticks[i]), int(ticks[i + 1])
                if t > last and (t < following or following <= last):
                    keep[i], last = True, t
            self._ticks_rejected += int((~keep).sum())
            self._held, out = frames[-1:], frames[:-1][keep]
        if len(out):
            self._last_tick = int(out["tick"][-1])
        return out

    def _keep(self, frames: np.ndarray) -> None:
        with self._changed:
            self._batches.append(frames)
            self._kept += len(frames)
            while self._kept - len(self._batches[0]) >= self._history_frames:
                old = self._batches.popleft()
                self._kept -= len(old)
                self._first += len(old)
                self._dropped_tick = int(old["tick"][-1])
            self._changed.notify_all()

    def _check(self) -> None:
        if self._error is not None:
            raise StageError(f"telemetry port {self.serial.port}: {self._error}")

    @property
    def counters(self) -> TelemetryCounters:
        """frames, crc_errors, bytes_discarded, frames_lost (sequence gaps), ticks_rejected."""
        return dataclasses.replace(self._decoder.counters, ticks_rejected=self._ticks_rejected)

    def read_batch(self, timeout: float = 1.0) -> np.ndarray:
        """Every frame since the last call (waiting up to `timeout` s for one); maybe empty.
        Frames that fell out of the history before being read are skipped."""
        with self._changed:
            self._changed.wait_for(lambda: self._first + self._kept > self._cursor or self._error, timeout)
            self._check()
            start = max(self._cursor, self._first)
            self._cursor = index = self._first + self._kept
            parts = []
            for batch in reversed(self._batches):
                if index <= start:
                    break
                index -= len(batch)
                parts.append(batch[max(0, start - index):])
            return np.concatenate(parts[::-1]) if parts else np.zeros(0, self.dtype)

    def sample_at(self, tick: int, timeout_s: float = 5.0) -> np.void:
        """The first frame whose stage clock is >= tick, waiting up to timeout_s for it."""
        def found():
            first = None
            for batch in reversed(self._batches):
                if batch["tick"][-1] < tick:
                    break
                first = batch
            return None if first is None else first[int(np.searchsorted(first["tick"], tick))]

        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                self._check()
                if self._dropped_tick >= tick:
                    raise StageError(f"telemetry of stage tick {tick} is no longer kept "
                                     f"(history of {self._history_frames} frames)")
                frame = found()
                if frame is not None:
                    return frame
                left = deadline - time.monotonic()
                if left <= 0:
                    last = int(self._batches[-1]["tick"][-1]) if self._batches else None
                    raise StageTimeout(f"no telemetry frame at or after stage tick {tick} within {timeout_s:g} s "
                                       f"(last frame at tick {last})")
                self._changed.wait(left)

    def close(self) -> None:
        self._running = False
        self._thread.join(1.0)
        self.serial.close()

    def __enter__(self) -> TelemetryReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["TelemetryReader"]
