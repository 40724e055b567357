"""The one consumer of a stage's telemetry: every batch goes to the recording, and is
kept for a while so the plans can ask for a sample at a stage tick (the reference
sensor) or a stretch of trace (tracking error)."""

from __future__ import annotations

import time

import numpy as np

from drivers import StageError
from drivers.protocol import TICK_S

TS = TICK_S
LOG_BATCH_ROWS = 20_000
MAX_WAIT_S = 60.0  # the longest wait for telemetry, however far ahead the tick asked for
NEAR_PERIODS = 2  # a reading comes from frames at most this many frame periods from its tick


def frame_columns(batch: np.ndarray) -> dict:
    """A batch of decoded telemetry frames (drivers.protocol.telemetry.frame_dtype) as columns."""
    return {name: np.ascontiguousarray(batch[name]) for name in batch.dtype.names}


class TelemetryTimeout(TimeoutError):
    pass


class TelemetryGap(StageError):
    """No telemetry frame near enough to the stage tick asked for: frames were lost or
    dropped there (the reader's counters say how many). A reading from further off could
    be anything."""


class TelemetryTap:
    def __init__(self, reader, recording=None, controller: str = "", axes=("X", "Y"), keep_ticks: int = 200_000,
                 before_blocking=None, telemetry_file=None):
        self.reader, self.recording, self.controller, self.axes = reader, recording, controller, axes
        self.before_blocking = before_blocking  # tick -> None: have the stage run to a frame at or after it
        self.telemetry_file = telemetry_file  # a TelemetryFile that every frame read also goes to
        self.keep_ticks = keep_ticks
        self._chunks: list[dict] = []
        self._unlogged: list[dict] = []
        self._unlogged_rows = 0
        self.latest = -1

    def poll(self, timeout_s: float = 0.05) -> None:
        batch = self.reader.read_batch(timeout_s)
        if batch is None or len(batch) == 0:
            return
        cols = frame_columns(batch)
        self._chunks.append(cols)
        self.latest = int(cols["tick"][-1])
        if self.telemetry_file is not None:
            self.telemetry_file.write(cols)
        if self.recording is not None:
            self._unlogged.append(cols)
            self._unlogged_rows += len(cols["tick"])
            if self._unlogged_rows >= LOG_BATCH_ROWS:
                self.flush()
        self._prune()

    def flush(self) -> None:
        """Send what was read to the recording, as one batch (a send per poll would dominate)."""
        if self.telemetry_file is not None:
            self.telemetry_file.flush()
        if not self._unlogged:
            return
        cols = {k: np.concatenate([c[k] for c in self._unlogged]) for k in self._unlogged[0]}
        self._unlogged, self._unlogged_rows = [], 0
        self.recording.log_frames(self.controller, cols, self.axes)

    def _prune(self) -> None:
        horizon = self.latest - self.keep_ticks
        while len(self._chunks) > 1 and self._chunks[0]["tick"][-1] < horizon:
            self._chunks.pop(0)

    def wait_for(self, tick: int, timeout_s: float) -> None:
        """Poll until a frame at or after stage tick `tick` has come (at most MAX_WAIT_S)."""
        if self.latest < tick and self.before_blocking is not None:
            self.before_blocking(tick)
        timeout_s = min(timeout_s, MAX_WAIT_S)
        deadline = time.monotonic() + timeout_s
        while self.latest < tick:
            if time.monotonic() > deadline:
                raise TelemetryTimeout(f"no telemetry up to stage tick {tick} within {timeout_s:.1f} s "
                                       f"(last frame at tick {self.latest})")
            self.poll()

    def _timeout(self, tick: int) -> float:
        return min(MAX_WAIT_S, 5.0 + max(0, tick - self.latest) * TS)  # a real stage runs in real time

    def _near(self, tick: int, n: int = 3) -> tuple[dict, int] | None:
        """The frames around stage tick `tick` (up to n either side, from its chunk and the
        ones next to it) as columns, and the index among them of the first at or after it;
        None if no frame is that late."""
        j = next((j for j, c in enumerate(self._chunks) if c["tick"][-1] >= tick), None)
        if j is None:
            return None
        parts = self._chunks[max(0, j - 1):j + 2]
        k = int(np.searchsorted(np.concatenate([p["tick"] for p in parts]), tick))
        lo = max(0, k - n)
        return {name: np.concatenate([p[name] for p in parts])[lo:k + n] for name in parts[0]}, k - lo

    def _near_enough(self, tick: int, frame_tick: int, window: dict) -> None:
        ticks = window["tick"]
        period = int(np.diff(ticks).min()) if len(ticks) > 1 else 0
        if abs(frame_tick - tick) > NEAR_PERIODS * max(period, 1):
            raise TelemetryGap(f"no telemetry near stage tick {tick}: the nearest frame is at tick {frame_tick}, "
                               f"{abs(frame_tick - tick)} ticks away (frames every {period}); frames were lost or "
                               f"dropped there (reader counters: {self._counters()})")

    def _counters(self):
        return getattr(self.reader, "counters", "n/a")

    def sample(self, tick: int) -> dict:
        """The first frame at or after stage tick `tick`, as {column: value}. TelemetryGap
        if it is further than NEAR_PERIODS frame periods from the tick."""
        self.wait_for(tick, self._timeout(tick))
        found = self._near(tick)
        if found is None:
            raise TelemetryTimeout(f"telemetry for stage tick {tick} is no longer kept")
        window, k = found
        self._near_enough(tick, int(window["tick"][k]), window)
        return {name: v[k] for name, v in window.items()}

    def trace(self, start_tick: int, end_tick: int) -> dict:
        """All frames from start_tick to end_tick, as {column: array} (empty over a gap)."""
        self.wait_for(end_tick, self._timeout(end_tick))
        parts = [c for c in self._chunks if c["tick"][-1] >= start_tick and c["tick"][0] <= end_tick]
        if not parts:  # frames lost on the UART (the reader's counters say how many): a gap
            return {k: v[:0] for k, v in self._chunks[-1].items()}
        joined = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        keep = (joined["tick"] >= start_tick) & (joined["tick"] <= end_tick)
        return {k: v[keep] for k, v in joined.items()}


    def at(self, tick: int, column: str) -> float:
        """`column` at stage tick `tick`, interpolated between the frames either side of it
        (frames come every `divider` ticks: which ones bracket a tick depends on when the
        run started, the value between them should not)."""
        after = self.sample(tick)
        if after["tick"] == tick:
            return float(after[column])
        window, k = self._near(tick)
        if k == 0:  # the first frame kept, and near (sample says so)
            return float(after[column])
        t0, t1 = int(window["tick"][k - 1]), int(after["tick"])
        self._near_enough(tick, t0, window)
        w = (tick - t0) / (t1 - t0)
        return float(window[column][k - 1] * (1.0 - w) + after[column] * w)


class TelemetryReference:
    """The reference sensor as carried in the telemetry (the simulator's interferometer)."""

    def __init__(self, tap: TelemetryTap):
        self.tap = tap

    def read(self, axis: str, at_tick: int) -> float:
        return self.tap.at(at_tick, f"{axis}.reference")


class EncoderReference:
    """No interferometer on this bench: score against the stage's own encoder."""

    def __init__(self, tap: TelemetryTap, resolution_m: float = 0.2e-6):
        self.tap, self.resolution = tap, resolution_m

    def read(self, axis: str, at_tick: int) -> float:
        return self.tap.at(at_tick, f"{axis}.encoder") * self.resolution
