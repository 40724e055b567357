"""The UART telemetry frame: CRC, round trip, resync after garbage, partial frames, lost frames."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.protocol.telemetry import TelemetryDecoder, crc16, encode_frames, frame_columns, wire_dtype
from plant_sim.model import Stage

SIZE = wire_dtype().itemsize


def trace(n=200, seed=0):
    stage = Stage(seed=seed)
    stage.enable_trace(1)
    stage.move("X", 1e-3)
    stage.run(n)
    return stage.take_trace()


def test_crc_is_ccitt_false():
    assert int(crc16(np.frombuffer(b"123456789", np.uint8)[None, :])[0]) == 0x29B1
    rows = np.random.default_rng(0).integers(0, 256, (50, 37), dtype=np.uint8)
    slow = []
    for row in rows:  # the textbook bit-wise definition
        crc = 0xFFFF
        for byte in row:
            crc ^= int(byte) << 8
            for _ in range(8):
                crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        slow.append(crc)
    assert crc16(rows).tolist() == slow


def test_frames_round_trip_in_the_units_of_the_stage_trace():
    cols = trace()
    data = encode_frames(cols, first_seq=10)
    assert len(data) == SIZE * len(cols["tick"]) and SIZE == 67 and data[:3] == b"\xa5\x5a\x3e"
    decoder = TelemetryDecoder()
    out = frame_columns(decoder.feed(data))
    assert out["seq"].tolist() == list(range(10, 10 + len(cols["tick"])))
    assert (out["tick"] == cols["tick"]).all()
    for axis in "XY":
        assert out[f"{axis}.target"] == pytest.approx(cols[f"{axis}.target"], abs=1e-12)
        assert out[f"{axis}.reference"] == pytest.approx(cols[f"{axis}.reference"], abs=0.51e-9)
        assert out[f"{axis}.profile"] == pytest.approx(cols[f"{axis}.profile"], abs=0.51e-9)
        assert (out[f"{axis}.encoder"] == cols[f"{axis}.encoder"]).all()
        assert (out[f"{axis}.state"] == cols[f"{axis}.state"]).all()
        assert out[f"{axis}.voltage"] == pytest.approx(cols[f"{axis}.voltage"], rel=1e-6)
    assert decoder.counters.frames == len(cols["tick"]) and decoder.counters.bytes_discarded == 0


def test_a_bad_crc_is_rejected_and_counted():
    data = bytearray(encode_frames(trace(20), 0))
    data[5 * SIZE + 30] ^= 0x01
    decoder = TelemetryDecoder()
    out = decoder.feed(bytes(data))
    assert 5 not in out["seq"] and len(out) == 19
    c = decoder.counters
    assert (c.crc_errors, c.bytes_discarded, c.frames_lost) == (1, SIZE, 1)


def test_resync_after_garbage_and_partial_frames_across_calls():
    frames = encode_frames(trace(100), 0)
    garbage = np.random.default_rng(3).integers(0, 256, 1000, dtype=np.uint8).tobytes() + b"\xa5\x5a\x3e\x01"
    stream = garbage + frames[:40 * SIZE] + b"\xa5" + frames[40 * SIZE:]
    decoder = TelemetryDecoder()
    got = [decoder.feed(stream[i:i + 7]) for i in range(0, len(stream), 7)]  # 7 bytes at a time
    seq = np.concatenate(got)["seq"]
    assert seq.tolist() == list(range(100))
    c = decoder.counters
    assert c.frames == 100 and c.frames_lost == 0 and c.bytes_discarded == len(garbage) + 1


def test_lost_frames_are_counted_from_the_sequence():
    frames = encode_frames(trace(50), 0)
    cut = frames[:10 * SIZE] + frames[13 * SIZE:30 * SIZE] + frames[31 * SIZE:]
    decoder = TelemetryDecoder()
    decoder.feed(cut[:1000])
    decoder.feed(cut[1000:])
    assert decoder.counters.frames == 46 and decoder.counters.frames_lost == 4


def test_a_sync_word_inside_a_payload_does_not_confuse_it():
    cols = trace(30)
    cols["X.encoder"] = np.full(30, 0x5AA5, dtype=np.int64)  # A5 5A in the payload of every frame
    data = encode_frames(cols, 0)
    decoder = TelemetryDecoder()
    assert len(decoder.feed(b"\x00" + data[:-1])) == 29  # misaligned start, last one cut
    assert len(decoder.feed(data[-1:])) == 1
    assert decoder.counters.crc_errors == 0 and decoder.counters.bytes_discarded == 1


def test_the_same_frames_and_counters_however_the_stream_is_cut():
    """The decoder's shortcuts (a read that is only the start of a frame, a read that ends
    inside the next frame) give what decoding the whole stream at once gives."""
    frames = bytearray(encode_frames(trace(60), 0))
    frames[7 * SIZE + 20] ^= 0x10  # a bad CRC
    rng = np.random.default_rng(5)
    stream = (bytes(frames[:20 * SIZE]) + b"\xa5" + bytes(frames[20 * SIZE:33 * SIZE]) + bytes(frames[40 * SIZE:41 * SIZE - 9])
              + rng.integers(0, 256, 300, dtype=np.uint8).tobytes() + bytes(frames[41 * SIZE:]))
    whole = TelemetryDecoder()
    expected = whole.feed(stream)
    assert whole.counters.crc_errors >= 1 and whole.counters.frames_lost > 0 and whole.counters.bytes_discarded > 0
    cuts = [1, 2, 3, SIZE - 1, SIZE, SIZE + 1, 2 * SIZE + 1, 4095]
    for piece in cuts + [None]:
        bounds = (list(range(0, len(stream), piece)) if piece else sorted(set(rng.integers(0, len(stream), 80).tolist()))) + [len(stream)]
        decoder = TelemetryDecoder()
        got = np.concatenate([decoder.feed(stream[a:b]) for a, b in zip([0, *bounds], bounds)])
        assert got.tobytes() == expected.tobytes(), piece
        assert decoder.counters == whole.counters, piece
