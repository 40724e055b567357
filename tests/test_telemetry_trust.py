"""The telemetry trusts only what one stage could have sent (hostile findings 1 and 2): a
second stream on the port (a seq taken again or going back, more frames than one a tick),
and frames stamped later than the stage's clock. Either makes every later wait and query
raise TelemetryUntrusted (a StageError: the rig stops with exit 3)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from drivers import StageError, TelemetryGap, TelemetryHistory, TelemetryUntrusted
from drivers.protocol.telemetry import TelemetryDecoder, encode_frames, wire_dtype
from drivers.telemetry import TICK_S
from tests.telemetry_frames import telemetry_columns

PERIOD = 49


def wire(ticks, first_seq: int = 0, seqs=None, offset_m: float = 0.0) -> np.ndarray:
    """Valid frames (good CRC) as a wire array; `seqs` overrides their numbers."""
    cols = telemetry_columns(ticks)
    for axis in ("X", "Y"):
        cols[f"{axis}.reference"] = cols[f"{axis}.reference"] + offset_m
    out = np.frombuffer(encode_frames(cols, first_seq), wire_dtype()).copy()
    if seqs is not None:
        from drivers.protocol.telemetry import crc16

        out["seq"] = seqs
        out["crc"] = crc16(out.view(np.uint8).reshape(len(out), out.dtype.itemsize)[:, 2:-2])
    return out


def interleave(first: np.ndarray, second: np.ndarray) -> bytes:
    both = np.empty(len(first) + len(second), first.dtype)
    both[0::2], both[1::2] = first, second
    return both.tobytes()


def assert_untrusted_from_then_on(reader, *words: str) -> None:
    for query in (lambda: reader.sample_at(PERIOD * 5, timeout_s=5), lambda: reader.read_batch(0),
                  lambda: reader.between(0, PERIOD * 5, timeout_s=5), lambda: reader.wait_for(10 ** 9, timeout_s=5)):
        with pytest.raises(TelemetryUntrusted) as err:
            query()
        assert isinstance(err.value, StageError)
        text = str(err.value)
        assert text.startswith("the telemetry cannot be trusted: ") and "telemetry port /dev/pts/" in text, text
        assert all(w in text for w in words), text


def wait_untrusted(reader, timeout_s: float = 10.0) -> None:
    with pytest.raises(TelemetryUntrusted):
        reader.wait_for(10 ** 9, timeout_s=timeout_s)  # woken by the reader thread's verdict, not the timeout


# ---- a second stream on the port -------------------------------------------------------
def test_a_twin_with_the_same_seq_and_tick_after_each_frame_is_a_second_stream(telemetry_pty):
    reader, port = telemetry_pty
    ticks = range(0, PERIOD * 40, PERIOD)
    os.write(port, interleave(wire(ticks), wire(ticks, offset_m=10e-6)))
    wait_untrusted(reader)
    assert_untrusted_from_then_on(reader, "seq 0 came twice in a row", "a second stream on the port")


def test_a_twin_before_each_frame_is_a_second_stream_too(telemetry_pty):
    """Before this fix the later frame of a repeated seq was kept silently: the run passed."""
    reader, port = telemetry_pty
    ticks = range(0, PERIOD * 40, PERIOD)
    os.write(port, interleave(wire(ticks, offset_m=10e-6), wire(ticks)))
    wait_untrusted(reader)
    assert_untrusted_from_then_on(reader, "came twice in a row")


def test_a_stream_with_its_own_seq_and_ticks_between_is_a_second_stream(telemetry_pty):
    reader, port = telemetry_pty
    ticks = np.arange(0, PERIOD * 40, PERIOD)
    os.write(port, interleave(wire(ticks), wire(ticks + 24, first_seq=7_000_000, offset_m=10e-6)))
    wait_untrusted(reader)
    assert_untrusted_from_then_on(reader, "seq 1 came after seq 7000000")


def test_seqs_running_ahead_of_one_frame_a_tick_are_more_than_the_stage_sends(telemetry_pty):
    """The real stream replaced from frame 10 on by one numbered on its own."""
    reader, port = telemetry_pty
    ticks = list(range(0, PERIOD * 40, PERIOD))
    seqs = list(range(10)) + list(range(7_000_000, 7_000_030))
    os.write(port, wire(ticks, seqs=seqs).tobytes())
    wait_untrusted(reader)
    assert_untrusted_from_then_on(reader, f"seq 9 to 7000000 is 6999991 frames from stage tick {9 * PERIOD} "
                                          f"to {10 * PERIOD}", "one a tick at most")


def test_one_stream_with_frames_lost_and_a_rate_change_is_trusted(telemetry_pty):
    """Frames the port dropped (a gap in seq, no more than the ticks between), every tick while
    a landing settles, and frames cut by the ends of writes: all one stage's."""
    reader, port = telemetry_pty
    ticks = [*range(0, PERIOD * 20, PERIOD), *range(PERIOD * 20, PERIOD * 20 + 300), *range(PERIOD * 30, PERIOD * 60, PERIOD)]
    frames = wire(ticks)
    kept = np.concatenate([frames[:15], frames[40:]]).tobytes()  # 25 frames lost
    for i in range(0, len(kept), 1000):
        os.write(port, kept[i:i + 1000])
    assert reader.sample_at(PERIOD * 58, timeout_s=10)["tick"] == PERIOD * 58
    assert reader.counters.frames_lost == 25 and reader.counters.ticks_rejected == 0


def test_the_decoder_alone_still_takes_a_jump_back_as_a_restart():
    """The counters stay what they were: frames_lost counts gaps; the reader judges the stream."""
    decoder = TelemetryDecoder()
    decoder.feed(wire(range(0, 490, 49), first_seq=100).tobytes())
    decoder.feed(wire(range(0, 490, 49), first_seq=0).tobytes())
    assert decoder.counters.frames_lost == 0 and decoder.counters.frames == 20


# ---- frames stamped ahead of the stage's clock -------------------------------------------
def history_with_clock(ticks, clock) -> tuple[TelemetryHistory, list]:
    """A history of frames at `ticks` whose stage_clock() reads the stage at `clock`; and
    the list of the clocks it gave (append to it: the stage's clock from then on)."""
    history = TelemetryHistory()
    history.add(TelemetryDecoder().feed(wire(ticks).tobytes()))
    asked = [clock]

    def stage_clock(reaching: int) -> int:
        asked.append(asked[-1])
        return asked[-1]

    history.stage_clock = stage_clock
    return history, asked


def test_a_reading_from_telemetry_stamped_ahead_of_the_stage_clock_is_refused():
    """The frames say tick 9751 when the stage (PING) is at tick 4900 - 15000 + 9751: a tap
    that added 15000 ticks hands out, for 500 ms after a move, what the stage did mid-move."""
    ticks = np.arange(0, 9800, PERIOD) + 15000
    history, _ = history_with_clock(ticks, clock=9800)
    with pytest.raises(TelemetryUntrusted, match="telemetry runs ahead of the stage's clock by 14951 ticks"):
        history.at(15000 + 4900, "X.reference")
    with pytest.raises(TelemetryUntrusted, match="ahead of the stage's clock"):
        history.between(15000, 15000 + 490)  # and from then on, whatever is asked
    with pytest.raises(TelemetryUntrusted):
        history.read_batch(0)


def test_telemetry_behind_the_stage_clock_is_read_and_asks_the_clock_once_per_new_frames():
    history, asked = history_with_clock(range(0, 9800, PERIOD), clock=9800)
    assert history.at(4900, "X.reference") == pytest.approx(4900e-9)
    assert history.at(2450, "X.reference") == pytest.approx(2450e-9)
    assert len(history.between(0, 9000)) == 184
    assert len(asked) == 2  # every frame that had come was checked the first time
    history.add(TelemetryDecoder().feed(wire(range(9800, 9900, PERIOD), first_seq=200).tobytes()))
    asked.append(9950)
    history.at(9850, "X.reference")
    assert len(asked) == 4


def test_without_a_stage_clock_nothing_is_asked():
    history = TelemetryHistory()
    history.add(TelemetryDecoder().feed(wire(np.arange(0, 980, PERIOD) + 15000).tobytes()))
    assert history.sample_at(15000)["tick"] == 15000


# ---- what the waits and the gaps say ------------------------------------------------------
def test_a_tick_no_longer_kept_says_the_stage_ran_on_past_it():
    history = TelemetryHistory(keep_ticks=10_000)
    for start in range(0, 100_000, 1000):
        history.add(TelemetryDecoder().feed(wire(range(start, start + 1000), first_seq=start).tobytes()))
    with pytest.raises(TelemetryGap, match=r"stage tick 50000 is no longer kept: the stage clock had run 49999 ticks "
                                           r"\(5\.1 s of stage time\) past it before it was read"):
        history.between(50_000, history.latest)


def test_a_wait_lasts_5_s_plus_the_stage_time_still_to_come_at_most_60_s():
    """docs/telemetry.md: as the code does (a freeze 31000 ticks before the tick: 8.2 s)."""
    history = TelemetryHistory()
    history.add(TelemetryDecoder().feed(wire(range(0, 980, PERIOD)).tobytes()))
    assert history.timeout_for(history.latest + 31_000) == pytest.approx(5.0 + 31_000 * TICK_S)
    assert history.timeout_for(history.latest) == 5.0
    assert history.timeout_for(history.latest + 10 ** 7) == 60.0


def test_a_trace_costs_no_round_trip_and_is_covered_by_the_reading_after_it():
    history, asked = history_with_clock(np.arange(0, 9800, PERIOD) + 15000, clock=9800)
    assert len(history.between(15000, 16000)) == 21 and len(asked) == 1  # handed out, not asked
    with pytest.raises(TelemetryUntrusted, match="ahead of the stage's clock"):
        history.at(16000, "X.reference")  # the plan's reading after its trace, before it scores either


def test_a_gap_from_a_stream_stamped_ahead_names_that_cause():
    history = TelemetryHistory(keep_ticks=1000)
    for start in range(0, 10_000, 1000):
        history.add(TelemetryDecoder().feed(wire(range(start, start + 1000), first_seq=start).tobytes()))
    history.stage_clock = lambda reaching: 4000
    with pytest.raises(TelemetryUntrusted, match="telemetry runs ahead of the stage's clock by 5999 ticks"):
        history.between(100, 200)


# ---- end to end: `rig run` behind a tap on the telemetry port (benchmarks/repro/telemetry_*.py) ----
def _twin_before(frames: np.ndarray) -> np.ndarray:
    """A second stream's frame (same seq and tick, the reference 10 um off) before each real one."""
    from rig.testing.hostile import twin_frames

    both = twin_frames(10e-6)(frames)
    out = both.copy()
    out[0::2], out[1::2] = both[1::2], both[0::2]
    return out


def _ahead(frames: np.ndarray) -> np.ndarray:
    frames = frames.copy()
    frames["tick"] += 15000
    return frames


@pytest.mark.e2e
@pytest.mark.parametrize(("change", "said"), [
    (_twin_before, "came twice in a row: a second stream on the port"),
    (_ahead, "telemetry runs ahead of the stage's clock by "),
], ids=["second stream before the real one", "ticks 15000 ahead"])
def test_the_rig_stops_with_exit_3_on_telemetry_one_stage_could_not_send(tmp_path, change, said):
    """The hostile lab's bench (plant-sim on slcan, a tap on the telemetry pty), with the
    station's plant-sim in lockstep: each attack is seen the same way every time."""
    from rig.testing.hostile import TelemetryTap, bench, finish, frame_mangle, start_rig, station_file, wait_rows

    with bench(1) as ep:  # the run's seed (a plant-sim of another is refused)
        tap = TelemetryTap(ep["telemetry"])
        try:
            station = station_file(tmp_path, ep["can"][0], tap.port)
            station.write_text(station.read_text().replace('name = "hostile"\n', 'name = "hostile"\nplant_sim = true\n'))
            out = tmp_path / "run"
            proc = start_rig("run", "random", "--controller", "smc-ft", "--seed", "1", "--rerun", "off",
                             "-o", "count=12", "--station", str(station), "--out", str(out))
            assert wait_rows(out, 3, proc)
            tap.mangle = frame_mangle(change)()
            rc, text, hung = finish(proc)
        finally:
            tap.close()
    assert not hung and rc == 3, text
    assert "TelemetryUntrusted: the telemetry cannot be trusted: " in text and said in text, text
    assert "Traceback" not in text
