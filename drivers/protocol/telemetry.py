"""The UART telemetry frame (the paper's FreeMaster debug port): one frame per
trace sample, written by the firmware (plant_sim) and decoded by the host.

    sync   2 bytes  A5 5A
    length 1 byte   bytes from here to the CRC: 12 + 25 per axis (62 for X, Y)
    seq    u32      frame counter: a gap is frames lost
    tick   u64      stage clock, ticks of Ts = 102 us
    per axis, X then Y:
      target    i32  encoder counts (0.2 um)       profile   i32  nm (profile setpoint)
      reference i32  nm (reference sensor)         encoder   i32  counts
      voltage   f32  V                             sigma     f32  m (sliding variable)
      state     u8   AxisState
    crc    u16      CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
                    final xor) over length..last payload byte
All little-endian. See docs/telemetry.md.

The decoder works on whole buffers with numpy: about 2-5 million frames a second.
"""

from __future__ import annotations

import binascii

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from . import AXES, COUNT_M

SYNC = b"\xa5\x5a"
NM = 1e-9

_AXIS_WIRE = [("target", "<i4"), ("profile", "<i4"), ("reference", "<i4"), ("encoder", "<i4"),
              ("voltage", "<f4"), ("sigma", "<f4"), ("state", "u1")]
_AXIS_DECODED = [("target", "<f8"), ("profile", "<f8"), ("reference", "<f8"), ("encoder", "<i8"),
                 ("voltage", "<f4"), ("sigma", "<f4"), ("state", "u1")]
_SCALE = {"target": COUNT_M, "profile": NM, "reference": NM}  # wire integer -> metres


def wire_dtype(axes=AXES) -> np.dtype:
    return _wire_dtype(tuple(axes))


def frame_dtype(axes=AXES) -> np.dtype:
    return _frame_dtype(tuple(axes))


@cache  # built once: the simulator asks for it with every batch of frames
def _wire_dtype(axes: tuple) -> np.dtype:
    """One frame as it is on the wire (packed)."""
    fields = [("sync", "V2"), ("length", "u1"), ("seq", "<u4"), ("tick", "<u8")]
    fields += [(f"{axis}.{name}", kind) for axis in axes for name, kind in _AXIS_WIRE]
    return np.dtype(fields + [("crc", "<u2")])


@cache
def _frame_dtype(axes: tuple) -> np.dtype:
    """One decoded frame: positions in metres (encoder in counts), like Stage.take_trace()."""
    fields = [("seq", "<u4"), ("tick", "<i8")]
    return np.dtype(fields + [(f"{axis}.{name}", kind) for axis in axes for name, kind in _AXIS_DECODED])


def _crc_tables() -> tuple[np.ndarray, np.ndarray]:
    by_byte = np.arange(256, dtype=np.uint32) << 8
    for _ in range(8):
        by_byte = np.where(by_byte & 0x8000, (by_byte << 1) ^ 0x1021, by_byte << 1) & 0xFFFF
    by_byte = by_byte.astype(np.uint16)
    # two bytes at once: a 16-bit register fed 16 bits depends only on register ^ word
    v = np.arange(65536, dtype=np.uint32)
    once = ((v << 8) & 0xFFFF) ^ by_byte[v >> 8]
    twice = ((once << 8) & 0xFFFF) ^ by_byte[once >> 8]
    return by_byte, twice.astype(np.uint16)


_CRC8, _CRC16 = _crc_tables()


SMALL_BATCH = 256  # fewer rows than this: binascii's CRC in C, row by row, beats the table walk's per-call cost


def crc16(rows: np.ndarray) -> np.ndarray:
    """CRC-16/CCITT-FALSE of each row of a (frames, bytes) uint8 array."""
    rows = np.asarray(rows, dtype=np.uint8)
    n, width = rows.shape
    if 0 < width and n < SMALL_BATCH:  # (the lockstep's reads are a few frames each)
        data = np.ascontiguousarray(rows).tobytes()
        return np.array([binascii.crc_hqx(data[i:i + width], 0xFFFF) for i in range(0, n * width, width)], dtype=np.uint16)
    crc = np.full(n, 0xFFFF, dtype=np.uint16)
    pairs = width // 2
    if pairs:
        # big-endian words, one contiguous row per position in the frame: each step a plain gather
        words = np.ascontiguousarray(rows[:, :2 * pairs]).view(">u2").T.astype(np.uint16)
        index = np.empty(n, np.uint16)
        for word in words:
            np.bitwise_xor(crc, word, out=index)
            np.take(_CRC16, index, out=crc)
    if width % 2:
        crc = ((crc << 8) ^ _CRC8[(crc >> 8) ^ rows[:, -1]]).astype(np.uint16)
    return crc


def encode_frames(columns: dict, first_seq: int, axes=AXES) -> bytes:
    """Frames for trace rows given as columns in Stage.take_trace() units (positions in
    metres, encoder in counts), numbered from first_seq."""
    dtype = wire_dtype(axes)
    n = len(columns["tick"])
    out = np.zeros(n, dtype)
    out["sync"] = SYNC
    out["length"] = dtype.itemsize - 5
    out["seq"] = (first_seq + np.arange(n, dtype=np.uint64)) & 0xFFFFFFFF
    out["tick"] = columns["tick"]
    for axis in axes:
        for name, _ in _AXIS_WIRE:
            key = f"{axis}.{name}"
            values = columns[key]
            out[key] = np.rint(values / _SCALE[name]) if name in _SCALE else values
    raw = out.view(np.uint8).reshape(n, dtype.itemsize)
    out["crc"] = crc16(raw[:, 2:-2])
    return out.tobytes()


def frame_columns(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Decoded frames as {column: array}, e.g. {"tick": ..., "X.reference": ...}."""
    if frames.dtype.names is None:
        raise TypeError(f"frames must be a structured array, not {frames.dtype}")
    return {name: frames[name] for name in frames.dtype.names}


@dataclass(frozen=True)
class TelemetryCounters:
    frames: int = 0  # good frames decoded
    crc_errors: int = 0  # frames with a sync and length that failed their CRC
    bytes_discarded: int = 0  # bytes that were not part of a good frame (garbage, bad frames)
    frames_lost: int = 0  # gaps in the sequence counter
    ticks_rejected: int = 0  # good frames whose tick did not fit their neighbours (TelemetryReader drops them)


class TelemetryDecoder:
    """Feed it bytes as they come; it returns the good frames, decoded, and keeps a
    partial frame at the end for the next call."""

    def __init__(self, axes: Sequence[str] = AXES) -> None:
        self.wire = wire_dtype(axes)
        self.dtype = frame_dtype(axes)
        self.size = self.wire.itemsize
        self._length = self.size - 5
        self._axes = tuple(axes)
        self._tail = b""
        self._last_seq: int | None = None
        self.frames = self.crc_errors = self.bytes_discarded = self.frames_lost = 0

    @property
    def counters(self) -> TelemetryCounters:
        return TelemetryCounters(self.frames, self.crc_errors, self.bytes_discarded, self.frames_lost)

    def feed(self, data: bytes) -> np.ndarray:
        raw = self._tail + bytes(data)
        if len(raw) < self.size and raw.startswith(SYNC):  # the start of a frame, nothing more yet
            self._tail = raw
            return np.zeros(0, self.dtype)
        buf = np.frombuffer(raw, dtype=np.uint8)
        starts = self._aligned_frames(raw, buf)
        end = int(starts[-1]) + self.size if len(starts) else -1
        if end >= 0 and len(raw) - end < self.size and (raw.startswith(SYNC, end) or raw[end:] in (b"", SYNC[:1])):
            keep_from = end  # the common case: what is left is the start of the next frame, or nothing
        else:
            if not (len(starts) and end == len(buf)):
                starts = self._search(buf, starts)
            keep_from = self._keep_from(buf, starts)
        self.bytes_discarded += keep_from - len(starts) * self.size
        self._tail = raw[keep_from:]
        return self._decode(self._rows(buf, starts))

    def _rows(self, buf: np.ndarray, starts: np.ndarray) -> np.ndarray:
        n = len(starts)
        if n and starts[-1] - starts[0] == (n - 1) * self.size:  # back to back: a view, no gather
            return buf[starts[0]:starts[0] + n * self.size].reshape(n, self.size)
        return buf[starts[:, None] + np.arange(self.size)] if n else np.zeros((0, self.size), np.uint8)

    def _valid(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(has sync and length, and also its CRC) for each row."""
        framed = (rows[:, 0] == 0xA5) & (rows[:, 1] == 0x5A) & (rows[:, 2] == self._length)
        good = framed.copy()
        if framed.all():
            good = crc16(rows[:, 2:-2]) == (rows[:, -2] | (rows[:, -1].astype(np.uint16) << 8))
        elif framed.any():
            sel = rows[framed]
            good[framed] = crc16(sel[:, 2:-2]) == (sel[:, -2] | (sel[:, -1].astype(np.uint16) << 8))
        return framed, good

    def _aligned_frames(self, raw: bytes, buf: np.ndarray) -> np.ndarray:
        """The common case: good frames back to back from the first sync on."""
        first = raw.find(SYNC)
        if first < 0:
            return np.zeros(0, np.int64)
        count = (len(buf) - first) // self.size
        _, good = self._valid(buf[first:first + count * self.size].reshape(count, self.size))
        n = count if good.all() else int(np.argmin(good))
        return first + self.size * np.arange(n, dtype=np.int64)

    def _search(self, buf: np.ndarray, known: np.ndarray) -> np.ndarray:
        """Every complete good frame after the aligned run, wherever it starts (resync)."""
        begin = int(known[-1]) + self.size if len(known) else 0
        rest = buf[begin:]
        cand = begin + np.flatnonzero((rest[:-1] == 0xA5) & (rest[1:] == 0x5A))
        cand = cand[cand + self.size <= len(buf)]
        if not len(cand):
            return known
        framed, good = self._valid(buf[cand[:, None] + np.arange(self.size)])
        found = cand[good]
        if len(found) > 1 and np.any(np.diff(found) < self.size):  # a false sync that passed its CRC
            chosen, end = [], -1
            for p in found.tolist():
                if p >= end:
                    chosen.append(p)
                    end = p + self.size
            found = np.array(chosen, dtype=np.int64)
        bad = cand[framed & ~good]
        if len(bad) and len(found):  # a sync inside a good frame is payload, not a bad frame
            i = np.searchsorted(found, bad, side="right") - 1
            bad = bad[(i < 0) | (bad >= found[np.maximum(i, 0)] + self.size)]
        self.crc_errors += len(bad)
        return np.concatenate([known, found])

    def _keep_from(self, buf: np.ndarray, starts: np.ndarray) -> int:
        """Where the bytes kept for the next call begin: a frame not complete yet (or half a sync)."""
        end = int(starts[-1]) + self.size if len(starts) else 0
        tail = buf[end:]
        cand = end + np.flatnonzero((tail[:-1] == 0xA5) & (tail[1:] == 0x5A))
        incomplete = cand[cand + self.size > len(buf)]
        if len(incomplete):
            return int(incomplete[0])
        return len(buf) - 1 if len(buf) > end and buf[-1] == 0xA5 else len(buf)

    def _decode(self, rows: np.ndarray) -> np.ndarray:
        wire = np.ascontiguousarray(rows).view(self.wire).reshape(-1)
        out = np.empty(len(wire), self.dtype)
        out["seq"] = wire["seq"]
        out["tick"] = wire["tick"]
        for axis in self._axes:
            for name, _ in _AXIS_DECODED:
                key = f"{axis}.{name}"
                out[key] = wire[key] * _SCALE[name] if name in _SCALE else wire[key]
        self.frames += len(out)
        if len(out):
            seq = wire["seq"].astype(np.int64)
            if self._last_seq is not None:
                seq = np.concatenate([[self._last_seq], seq])
            gaps = np.diff(seq) % (1 << 32)
            self.frames_lost += int((gaps[(gaps > 1) & (gaps < 1 << 31)] - 1).sum())  # a jump back: a restart
            self._last_seq = int(wire["seq"][-1])
        return out


__all__ = ["SYNC", "TelemetryCounters", "TelemetryDecoder", "crc16", "encode_frames", "frame_columns",
           "frame_dtype", "wire_dtype"]
