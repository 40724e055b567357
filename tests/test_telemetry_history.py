"""The one telemetry history (drivers.telemetry): its queries, its bounded retention, its
sinks, a source pulled by whoever waits, and the reader that fills it from a serial port
(garbage, resync, a port that dies). Also the rig's sink that forwards it to the recording."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
import serial

from drivers import StageError, StageTimeout, TelemetryGap, TelemetryHistory, TelemetryReader, TelemetryTimeout
from drivers.protocol.telemetry import TelemetryDecoder, encode_frames
from rig.telemetry_sink import LOG_BATCH_ROWS, RecordingSink
from tests.telemetry_frames import telemetry_columns


def frames(ticks) -> np.ndarray:
    return TelemetryDecoder().feed(encode_frames(telemetry_columns(ticks), first_seq=0))


def filled(*batches, **kwargs) -> TelemetryHistory:
    history = TelemetryHistory(**kwargs)
    for batch in batches:
        history.add(frames(batch))
    return history


# ---- the queries ----------------------------------------------------------------------
def test_a_sample_is_the_first_frame_at_or_after_its_tick_across_batches():
    history = filled(range(0, 490, 49), range(490, 980, 49))
    assert history.sample_at(490)["tick"] == 490
    assert history.sample_at(491)["tick"] == 539
    assert history.sample_at(480)["tick"] == 490  # the first frame of the next batch
    assert history.at(480, "X.reference") == pytest.approx(480e-9)  # its neighbour in the batch before


def test_between_gives_every_frame_from_one_tick_to_another_both_included():
    history = filled(range(0, 490, 49), range(490, 980, 49), range(980, 1470, 49))
    trace = history.between(441, 1029)
    assert list(trace["tick"]) == list(range(441, 1030, 49))
    assert np.array_equal(trace["X.reference"], trace["tick"] * 1e-9)
    assert len(history.between(442, 489)) == 0  # between two frames: none


def test_waiting_for_a_tick_no_frame_reaches_is_a_telemetry_timeout_a_stage_timeout():
    history = filled(range(0, 490, 49))
    with pytest.raises(TelemetryTimeout, match="no telemetry up to stage tick 10000") as err:
        history.sample_at(10_000, timeout_s=0.2)
    assert isinstance(err.value, StageTimeout) and isinstance(err.value, StageError)


def test_a_wait_ends_when_another_thread_adds_the_frame():
    history = filled(range(0, 490, 49))
    started = threading.Event()

    def feed():
        started.wait()
        history.add(frames(range(490, 2000, 49)))

    threading.Thread(target=feed).start()
    history.before_blocking = lambda tick: started.set()  # called once the wait knows it must wait
    assert history.sample_at(1000, timeout_s=10)["tick"] == 1029


def test_retention_is_bounded_by_stage_time_and_an_old_tick_is_refused_not_guessed():
    history = TelemetryHistory(keep_ticks=10_000)
    for start in range(0, 1_000_000, 1000):  # 1000 batches of frames every tick
        history.add(frames(range(start, start + 1000)))
    assert len(history.between(history.latest - 10_000, history.latest)) == 10_001
    assert len(history.read_batch(0)) <= 11_000  # what is kept, whatever was never read
    with pytest.raises(TelemetryGap, match="no longer kept"):
        history.sample_at(500_000)
    with pytest.raises(TelemetryGap, match="no longer kept"):
        history.between(980_000, history.latest)
    assert history.sample_at(995_000)["tick"] == 995_000


def test_read_batch_gives_each_frame_once():
    history = filled(range(0, 490, 49))
    assert list(history.read_batch(0)["tick"]) == list(range(0, 490, 49))
    assert len(history.read_batch(0)) == 0
    history.add(frames(range(490, 980, 49)))
    history.add(frames(range(980, 1029, 49)))
    assert list(history.read_batch(0)["tick"]) == list(range(490, 1029, 49))


def test_every_sink_gets_every_batch_in_order_whether_queried_or_not():
    history = TelemetryHistory(keep_ticks=100)
    seen = []
    history.add_sink(lambda batch: seen.append(batch["tick"].copy()))
    for start in range(0, 10_000, 500):
        history.add(frames(range(start, start + 500, 7)))
    assert np.array_equal(np.concatenate(seen), np.concatenate([np.arange(s, s + 500, 7) for s in range(0, 10_000, 500)]))


def test_a_source_without_a_thread_is_pulled_by_the_wait():
    batches = [frames(range(s, s + 490, 49)) for s in range(0, 4900, 490)]
    asked = []

    def pull(timeout_s):
        asked.append(timeout_s)
        return batches.pop(0) if batches else frames([])

    history = TelemetryHistory(pull=pull)
    assert history.sample_at(2000)["tick"] == 2009
    assert len(asked) == 5  # only as far as the tick asked for
    with pytest.raises(TelemetryTimeout):
        history.wait_for(10_000, timeout_s=0.3)  # the source has nothing more: pulled until the timeout


# ---- the reader on a serial port --------------------------------------------------
def test_the_reader_finds_the_frames_again_after_garbage(telemetry_pty):
    reader, port = telemetry_pty
    good = encode_frames(telemetry_columns(range(0, 49 * 20, 49)), first_seq=0)
    more = encode_frames(telemetry_columns(range(49 * 20, 49 * 40, 49)), first_seq=20)
    cut = 3 * len(good) // 20  # after the third frame
    os.write(port, b"\x00\xa5\x5a\x13garbage" + good[:cut] + b"\xa5" + good[cut:] + b"\xff" * 37 + more)
    assert reader.sample_at(49 * 38, timeout_s=10)["tick"] == 49 * 38
    assert list(reader.between(0, 49 * 38)["tick"]) == list(range(0, 49 * 39, 49))
    counters = reader.counters
    assert counters.bytes_discarded == len(b"\x00\xa5\x5a\x13garbage") + 1 + 37 and counters.frames == 40


def test_a_sink_given_to_the_reader_gets_every_frame_from_the_first():
    master, slave = os.openpty()
    seen = []
    try:
        with TelemetryReader(serial.Serial(os.ttyname(slave)), sinks=(lambda batch: seen.append(batch["tick"]),)) as reader:
            os.write(master, encode_frames(telemetry_columns(range(0, 49 * 30, 49)), first_seq=0))
            reader.wait_for(49 * 28, timeout_s=10)
        assert list(np.concatenate(seen)) == list(range(0, 49 * 29, 49))  # the last waits for the one after it
    finally:
        os.close(master)
        os.close(slave)


def test_a_burst_is_decoded_in_big_pieces_not_per_pty_read():
    """A landing at every tick comes as one burst, which a pty hands over ~4 KiB a read."""
    master, slave = os.openpty()
    batches = []
    n = 20_000  # 1.3 MB: some 330 pty reads
    data = memoryview(encode_frames(telemetry_columns(range(n)), first_seq=0))
    try:
        with TelemetryReader(serial.Serial(os.ttyname(slave)), sinks=(lambda batch: batches.append(len(batch)),)) as reader:
            writer = threading.Thread(target=lambda: [os.write(master, data[i:i + 65536]) for i in range(0, len(data), 65536)])
            writer.start()
            reader.wait_for(n - 2, timeout_s=30)
            writer.join()
        assert sum(batches) == n - 1 and list(reader.between(0, n - 2)["tick"]) == list(range(n - 1))
        assert len(batches) < n * 67 / 4096 / 4  # pieces of many pty reads each
    finally:
        os.close(master)
        os.close(slave)


def test_a_dead_port_stops_every_wait_with_one_clear_error(telemetry_pty):
    reader, port = telemetry_pty
    os.write(port, encode_frames(telemetry_columns(range(0, 49 * 10, 49)), first_seq=0))
    reader.wait_for(49 * 8, timeout_s=10)
    os.close(port)  # the far end goes away: the pty reads fail
    with pytest.raises(StageError, match="telemetry port /dev/pts/"):
        reader.wait_for(10 ** 6, timeout_s=10)
    with pytest.raises(StageError, match="telemetry port /dev/pts/"):
        reader.read_batch(0)


# ---- the rig's sink -----------------------------------------------------------------
class Recording:
    def __init__(self, fail: bool = False):
        self.sent, self.fail = [], fail

    def log_frames(self, controller, columns, axes):
        if self.fail:
            raise ValueError("the recording refused it")
        self.sent.append((controller, columns["tick"].copy()))


def test_the_sink_sends_every_frame_to_the_recording_in_batches_the_rest_on_close():
    recording = Recording()
    sink = RecordingSink(recording, "smc-ft")
    history = TelemetryHistory(keep_ticks=1000)
    history.add_sink(sink)
    n = 0
    while n < 2 * LOG_BATCH_ROWS + 1000:
        history.add(frames(range(n, n + 700)))
        n += 700
    sink.close()
    assert [len(ticks) for _, ticks in recording.sent] == [LOG_BATCH_ROWS + 300] * 2 + [700]  # of 700-frame batches
    assert np.array_equal(np.concatenate([t for _, t in recording.sent]), np.arange(n))
    assert {c for c, _ in recording.sent} == {"smc-ft"}


def test_a_send_the_recording_refused_is_raised_not_lost():
    sink = RecordingSink(Recording(fail=True), "pid")
    sink(frames(range(100)))
    with pytest.raises(ValueError, match="refused"):
        sink.close()
