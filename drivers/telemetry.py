"""The stage's UART telemetry on the host: one history of decoded frames with its queries
(TelemetryHistory), and the reader that fills it from a serial port (TelemetryReader).

    reader = TelemetryReader("/dev/ttyUSB0")
    frame = reader.sample_at(done.tick + 4902)       # the first frame at or after a stage tick
    frame["X.reference"]
    x = reader.at(done.tick + 4902, "X.reference")  # interpolated between the frames either side
    trace = reader.between(start, done.tick)         # every frame from one tick to another
    batch = reader.read_batch(timeout=0.5)           # the frames since the last read_batch
    reader.add_sink(write)                           # write(frames) for every batch as it comes

The history keeps the last `keep_ticks` of stage time (KEEP_TICKS: 20 s, about 19 MB at one
frame per tick), whoever reads it. A reading is refused (TelemetryGap) when its frame is
more than NEAR_PERIODS frame periods from the tick asked for (frames lost or dropped there)
or no longer kept; a wait that sees no frame late enough raises TelemetryTimeout.

The stage clock only goes forward, so a frame whose tick does not lie between the frame
kept before it and the one after it (a tick far ahead, or back) is dropped and counted
(counters.ticks_rejected), however good its CRC. So each frame is given out once the next
one has come.

Frames one stage could not have sent make the telemetry untrusted (TelemetryUntrusted, from
every later wait and query): a seq taken again or going back (a second stream on the port),
more frames than one a tick for the stage time between them, or (with `stage_clock`, the
stage's clock as the CAN side reads it) a frame stamped later than the stage's clock was
when it came.
"""

from __future__ import annotations

import bisect
import dataclasses
import select
import threading
import time
from collections.abc import Callable

import numpy as np
import serial
import serial.threaded

from .port_read import read_now
from .errors import StageError, TelemetryGap, TelemetryTimeout, TelemetryUntrusted
from .protocol import AXES, TICK_S
from .protocol.telemetry import TelemetryCounters, TelemetryDecoder, frame_dtype

KEEP_TICKS = 200_000  # about 20 s of stage time: more than any plan looks back (a dwell, a move's trace)
MAX_WAIT_S = 60.0  # the longest wait for telemetry, however far ahead the tick asked for
NEAR_PERIODS = 2  # a reading comes from frames at most this many frame periods from its tick
NEIGHBOURS = 3  # frames either side of a reading that tell the frame period there
MAX_DIVIDER = 65535  # TELEMETRY_RATE's largest divider: no two frames in a row are further apart
FULL_READ = 4000  # a read this big (a pty gives at most 4095 bytes) is taken as part of a burst
BURST_BYTES = 1 << 18  # ... read on for up to this much before decoding
BURST_WAIT_S = 1e-3  # ... while the next piece comes within this

Sink = Callable[[np.ndarray], None]


class TelemetryHistory:
    """Decoded telemetry frames (drivers.protocol.telemetry.frame_dtype), oldest first, ticks
    rising, and the queries a test asks of them. Frames come in with add() (from a reader's
    thread), or, for a source with no thread of its own, are pulled by whoever waits:
    `pull(timeout_s)` returns the next frames (maybe none)."""

    def __init__(self, dtype: np.dtype | None = None, keep_ticks: int = KEEP_TICKS,
                 pull: Callable[[float], np.ndarray] | None = None, name: str = "telemetry", sinks: tuple = ()):
        self.dtype = frame_dtype() if dtype is None else dtype
        self.keep_ticks = keep_ticks
        self.name = name  # for messages: "telemetry port /dev/ttyUSB0"
        self.before_blocking: Callable[[int], None] | None = None  # tick -> None: have the stage run there (lockstep)
        # tick -> the stage's clock, from the CAN side: a reading at `tick` or later if one is known, else
        # read now (StageClient.clock_reaching)
        self.stage_clock: Callable[[int], int] | None = None
        self.latest = -1  # tick of the newest frame
        self._pull = pull
        self._sinks: list[Sink] = list(sinks)
        self._batches: list[np.ndarray] = []  # as they came
        self._ticks: list[np.ndarray] = []  # each batch's ticks, contiguous (searched without a copy)
        self._starts: list[int] = []  # stream index of each batch's first frame
        self._last_ticks: list[int] = []  # each batch's last tick (rising: bisect finds a tick's batch)
        self._end = 0  # stream index after the newest frame
        self._cursor = 0  # stream index of the next frame read_batch returns
        self._dropped_tick = -1  # the last tick that fell out of the history
        self._error: Exception | None = None
        self._untrusted: str | None = None  # what showed the frames are not one stage's: raised from then on
        self._clock_checked = -1  # frames up to this tick were no later than the stage's clock
        self._changed = threading.Condition()

    # ---- filling it -----------------------------------------------------------------
    def add_sink(self, sink: Sink) -> None:
        """sink(frames) is called with every batch added from now on, in the adding thread."""
        self._sinks.append(sink)

    def add(self, frames: np.ndarray) -> None:
        if frames is None or not len(frames):
            return
        with self._changed:
            self._batches.append(frames)
            self._ticks.append(np.ascontiguousarray(frames["tick"]))
            self._starts.append(self._end)
            self._last_ticks.append(int(self._ticks[-1][-1]))
            self._end += len(frames)
            self.latest = self._last_ticks[-1]
            old = bisect.bisect_left(self._last_ticks, self.latest - self.keep_ticks, 0, len(self._batches) - 1)
            if old:
                self._dropped_tick = self._last_ticks[old - 1]
                del self._batches[:old], self._ticks[:old], self._starts[:old], self._last_ticks[:old]
            self._changed.notify_all()
        for sink in self._sinks:
            sink(frames)

    def fail(self, error: Exception) -> None:
        """The source is gone (a dead port): every wait and query raises it from now on."""
        with self._changed:
            self._error = error
            self._changed.notify_all()

    def untrust(self, seen: str) -> TelemetryUntrusted:
        """Frames one stage could not have sent: every wait and query raises from now on."""
        with self._changed:
            if self._untrusted is None:
                self._untrusted = f"{seen} ({self.name})"
            self._changed.notify_all()
            return TelemetryUntrusted(self._untrusted)

    def _check(self) -> None:
        if self._untrusted is not None:
            raise TelemetryUntrusted(self._untrusted)
        if self._error is not None:
            raise StageError(f"{self.name}: {self._error}")

    # ---- waiting --------------------------------------------------------------------
    def timeout_for(self, tick: int) -> float:
        """How long to wait for `tick`: a real stage runs in real time (at most MAX_WAIT_S)."""
        return min(MAX_WAIT_S, 5.0 + max(0, tick - self.latest) * TICK_S)

    def wait_for(self, tick: int, timeout_s: float | None = None) -> None:
        """Until a frame at or after stage tick `tick` has come (at most MAX_WAIT_S of wall time)."""
        if self.latest < tick and self.before_blocking is not None:
            self.before_blocking(tick)
        timeout_s = min(self.timeout_for(tick) if timeout_s is None else timeout_s, MAX_WAIT_S)
        deadline = time.monotonic() + timeout_s
        while True:
            with self._changed:
                self._check()
                left = deadline - time.monotonic()
                if self.latest >= tick:
                    return
                if left <= 0:
                    raise TelemetryTimeout(f"no telemetry up to stage tick {tick} within {timeout_s:.1f} s "
                                           f"(last frame at tick {self.latest})")
                if self._pull is None:
                    self._changed.wait(left)
                    continue
            self.add(self._pull(min(left, 0.05)))

    # ---- the queries ----------------------------------------------------------------
    def _index(self, tick: int) -> int:
        """Stream index of the first frame kept at or after `tick` (self._end if none)."""
        j = bisect.bisect_left(self._last_ticks, tick)
        if j == len(self._batches):
            return self._end
        return self._starts[j] + int(self._ticks[j].searchsorted(tick))

    def _slice(self, start: int, stop: int) -> np.ndarray:
        """The frames kept from stream index start up to stop."""
        if not self._batches:
            return np.zeros(0, self.dtype)
        start = max(start, self._starts[0])
        parts = []
        j = max(0, bisect.bisect_right(self._starts, start) - 1)
        while j < len(self._batches) and self._starts[j] < stop:
            first = self._starts[j]
            parts.append(self._batches[j][max(0, start - first):stop - first])
            j += 1
        return np.concatenate(parts) if len(parts) > 1 else parts[0] if parts else np.zeros(0, self.dtype)

    def _kept(self, tick: int, what: str) -> None:
        if self._dropped_tick >= tick:
            ran = self.latest - tick
            raise TelemetryGap(f"{what} stage tick {tick} is no longer kept: the stage clock had run {ran} ticks "
                               f"({ran * TICK_S:.1f} s of stage time) past it before it was read, and the last "
                               f"{self.keep_ticks} are kept (a stage running faster than real time while the host "
                               f"was slow to ask)")

    def _not_ahead(self, tick: int) -> None:
        """After a reading at stage tick `tick` (not yet handed out): every frame that has
        come was sent before the stage's clock is read now, so none may be stamped later
        (stage_clock: a PING, unless a reading the CAN side already has reached the newest
        frame; the clock only runs on). A stream stamped ahead would give, for a tick, what the stage did
        before it. Asked once per reading past the frames checked last: a trace (between)
        is covered by the reading after it, and costs no round trip of its own."""
        with self._changed:
            self._check()
            if self.stage_clock is None or tick <= self._clock_checked:
                return
            latest = self._newest_tick()
        clock = int(self.stage_clock(latest))
        if latest > clock:
            raise self.untrust(f"telemetry runs ahead of the stage's clock by {latest - clock} ticks (a frame at "
                               f"stage tick {latest} had come when the stage's clock read {clock})")
        with self._changed:
            self._clock_checked = max(self._clock_checked, latest)

    def _newest_tick(self) -> int:
        """The tick of the newest frame that has come (a reader that holds one back: that one's)."""
        return self.latest

    def _near(self, tick: int) -> tuple[np.ndarray, int]:
        """The frames around stage tick `tick` (NEIGHBOURS either side) and the index among
        them of the first at or after it. Only once a frame that late has come."""
        self._kept(tick, "telemetry of")
        i = self._index(tick)
        lo = max(self._starts[0], i - NEIGHBOURS)
        return self._slice(lo, i + NEIGHBOURS), i - lo

    def _near_enough(self, tick: int, frame_tick: int, window: np.ndarray, k: int) -> None:
        """`window[k]` is the first frame at or after `tick`. Frames whose sequence numbers
        follow each other lost nothing between them, however far apart (the stage sends at
        two rates: every tick while a landing settles, the overview rate elsewhere); else
        the frames either side tell the period, and a gap of more than NEAR_PERIODS of it
        is frames lost."""
        if 0 < k < len(window) and (int(window["seq"][k]) - int(window["seq"][k - 1])) & 0xFFFFFFFF == 1 \
                and int(window["tick"][k]) - int(window["tick"][k - 1]) <= MAX_DIVIDER:
            return
        spacing = np.diff(window["tick"].astype(np.int64))
        either_side = [int(spacing[j]) for j in (k - 2, k) if 0 <= j < len(spacing)]
        period = max(either_side, default=0)
        if abs(frame_tick - tick) > NEAR_PERIODS * max(period, 1):
            raise TelemetryGap(f"no telemetry near stage tick {tick}: the nearest frame is at tick {frame_tick}, "
                               f"{abs(frame_tick - tick)} ticks away (frames every {period}); frames were lost or "
                               f"dropped there (counters: {self.describe_losses()})")

    def describe_losses(self) -> str:
        return "n/a"

    def sample_at(self, tick: int, timeout_s: float | None = None) -> np.void:
        """The first frame at or after stage tick `tick`, waiting for it (timeout_for(tick)
        unless given). TelemetryGap if it is more than NEAR_PERIODS frame periods from the tick."""
        self.wait_for(tick, timeout_s)
        try:
            with self._changed:
                window, k = self._near(tick)
                self._near_enough(tick, int(window["tick"][k]), window, k)
        except TelemetryGap:
            self._not_ahead(tick)  # a stream stamped ahead is the cause to name, if it is one
            raise
        self._not_ahead(tick)
        return window[k]

    def at(self, tick: int, column: str, timeout_s: float | None = None) -> float:
        """`column` at stage tick `tick`, interpolated between the frames either side of it
        (frames come every `divider` ticks: which ones bracket a tick depends on when the
        run started, the value between them should not)."""
        after = self.sample_at(tick, timeout_s)
        if after["tick"] == tick:
            return float(after[column])
        with self._changed:
            window, k = self._near(tick)
        if k == 0:  # the first frame kept, and near (sample_at says so)
            return float(after[column])
        t0, t1 = int(window["tick"][k - 1]), int(after["tick"])
        self._near_enough(tick, t0, window, k)
        w = (tick - t0) / (t1 - t0)
        return float(window[column][k - 1] * (1.0 - w) + after[column] * w)

    def between(self, start_tick: int, end_tick: int, timeout_s: float | None = None) -> np.ndarray:
        """Every frame from start_tick to end_tick (both included), once a frame at or after
        end_tick has come; empty over a gap. TelemetryGap if start_tick is no longer kept."""
        self.wait_for(end_tick, timeout_s)
        try:
            with self._changed:
                self._kept(start_tick, "the trace from")
                return self._slice(self._index(start_tick), self._index(end_tick + 1))
        except TelemetryGap:
            self._not_ahead(end_tick)  # a stream stamped ahead is the cause to name, if it is one
            raise

    def read_batch(self, timeout: float = 1.0) -> np.ndarray:
        """Every frame since the last call (waiting up to `timeout` s for one); maybe empty.
        Frames that fell out of the history before being read are skipped."""
        if self._pull is not None and self._end <= self._cursor:
            self.add(self._pull(timeout))
        with self._changed:
            self._changed.wait_for(lambda: self._end > self._cursor or self._error or self._untrusted, timeout)
            self._check()
            start, self._cursor = self._cursor, self._end
            return self._slice(start, self._end)


class TelemetryReader(TelemetryHistory):
    """A TelemetryHistory filled from a serial port by pyserial's ReaderThread."""

    def __init__(self, port: str | serial.Serial, baudrate: int = 3_000_000, *, axes=AXES,
                 keep_ticks: int = KEEP_TICKS, sinks: tuple = ()):
        """`sinks`: as add_sink, from the first frame on."""
        self.serial = port if isinstance(port, serial.Serial) else serial.Serial(port, baudrate)
        self._decoder = TelemetryDecoder(axes)
        super().__init__(self._decoder.dtype, keep_ticks, name=f"telemetry port {self.serial.port}", sinks=sinks)
        self._held = np.zeros(0, self.dtype)  # the newest frame, until the next shows it fits
        self._last_tick = -1  # of the last frame given out
        self._ticks_rejected = 0
        self._seq_seen: int | None = None  # of the last frame decoded
        self._given: tuple[int, int] | None = None  # (seq, tick) of the last frame given out
        self._closing = False
        self.serial.reset_input_buffer()
        self._thread = _PortReader(self.serial, lambda: _Frames(self))
        self._thread.name = "telemetry reader"
        self._thread.start()

    def _newest_tick(self) -> int:
        """The frame held back counts for the check of frames stamped ahead (in lockstep the clock
        stops right after it: a stream a period ahead would pass on the one before), unless its
        tick does not follow the last one given out (a glitch it may yet drop and count)."""
        with self._changed:
            held = int(self._held["tick"][0]) if len(self._held) else -1
            return held if 0 < held - self.latest <= MAX_DIVIDER else self.latest

    def _received(self, data: bytes) -> None:
        self.add(self._paced(self._in_order(self._one_stream(self._decoder.feed(data)))))

    def _lost(self, error: Exception | None) -> None:
        if not self._closing:
            self.fail(error or serial.SerialException("the port was closed"))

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

    def _one_stream(self, frames: np.ndarray) -> np.ndarray:
        """The frames as they came, if their seqs run forward from the last one's (a gap is
        frames lost); a seq taken again or going back is a second stream: untrusted, none."""
        if self._untrusted is not None:
            return frames[:0]
        if not len(frames):
            return frames
        seen = seq_taken_again(frames["seq"], self._seq_seen)
        self._seq_seen = int(frames["seq"][-1])
        if seen is not None:
            self.untrust(f"{seen}: a second stream on the port")
            return frames[:0]
        return frames

    def _paced(self, frames: np.ndarray) -> np.ndarray:
        """The frames given out, if the stage could have sent them: at most one a tick."""
        if not len(frames):
            return frames
        seen = too_many_frames(frames["seq"], frames["tick"], self._given)
        self._given = int(frames["seq"][-1]), int(frames["tick"][-1])
        if seen is not None:
            self.untrust(seen)
            return frames[:0]
        return frames

    @property
    def counters(self) -> TelemetryCounters:
        """frames, crc_errors, bytes_discarded, frames_lost (sequence gaps), ticks_rejected."""
        return dataclasses.replace(self._decoder.counters, ticks_rejected=self._ticks_rejected)

    def describe_losses(self) -> str:
        return str(self.counters)

    def close(self) -> None:
        self._closing = True
        self._thread.close()  # stops the thread (cancel_read wakes it), then closes the port

    def __enter__(self) -> TelemetryReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _steps(values: np.ndarray, before: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(each value but the first, the value before it), the first after `before` if given."""
    values = values.astype(np.int64)
    if before is None:
        return values[1:], values[:-1]
    return values, np.concatenate([[before], values[:-1]])


def seq_taken_again(seq: np.ndarray, before: int | None) -> str | None:
    """What shows that these seqs (as they came, after `before`) are not one counter running
    forward, which wraps at 2**32: a seq the same as the one before, or behind it."""
    now, then = _steps(seq, before)
    step = (now - then) % (1 << 32)
    bad = np.flatnonzero((step == 0) | (step >= 1 << 31))
    if not len(bad):
        return None
    i = int(bad[0])
    if step[i] == 0:
        return f"seq {now[i]} came twice in a row"
    return f"seq {now[i]} came after seq {then[i]}"


def too_many_frames(seq: np.ndarray, tick: np.ndarray, before: tuple[int, int] | None) -> str | None:
    """What shows that these frames (ticks rising, after the frame (seq, tick) `before`) are
    more than the stage sends: at most one a tick, so seq runs ahead by no more than the tick."""
    seq_now, seq_then = _steps(seq, None if before is None else before[0])
    tick_now, tick_then = _steps(tick, None if before is None else before[1])
    frames = (seq_now - seq_then) % (1 << 32)
    bad = np.flatnonzero(frames > tick_now - tick_then)
    if not len(bad):
        return None
    i = int(bad[0])
    return (f"seq {seq_then[i]} to {seq_now[i]} is {frames[i]} frames from stage tick {tick_then[i]} to {tick_now[i]}, "
            f"more than the stage sends (one a tick at most)")


class _Frames(serial.threaded.Protocol):
    """What the read loop hears, handed to the reader. A burst (a landing at every tick) is
    handed on in pieces of up to BURST_BYTES: a pty gives at most ~4 KiB a read, and
    decoding each alone would cost more than the bytes. What is already waiting goes with
    each piece (pyserial's loop reads the first byte of a write on its own)."""

    def __init__(self, reader: TelemetryReader):
        self.reader = reader
        self.port: serial.Serial | None = None

    def connection_made(self, transport) -> None:
        self.port = transport.serial

    def data_received(self, data: bytes) -> None:
        chunks, size = [data], len(data)
        port = self.port
        while size < BURST_BYTES and port is not None and hasattr(port, "fileno"):
            more = read_now(port)  # (the read loop's wait ends at the first byte: the rest follows it)
            if not more:
                if len(chunks[-1]) < FULL_READ:
                    break
                ready, _, _ = select.select([port], [], [], BURST_WAIT_S)  # more of the burst on its way?
                if not ready:
                    break
                more = read_now(port, ready=True)
            chunks.append(more)
            size += len(more)
        self.reader._received(b"".join(chunks) if len(chunks) > 1 else data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.reader._lost(exc)


class _PortReader(serial.threaded.ReaderThread):
    def run(self) -> None:
        try:
            super().run()
        except Exception as err:  # an OSError pyserial let through (in_waiting on a vanished port)
            self.alive = False
            if self.protocol is not None:
                self.protocol.connection_lost(err)


__all__ = ["KEEP_TICKS", "MAX_WAIT_S", "NEAR_PERIODS", "TelemetryHistory", "TelemetryReader"]
