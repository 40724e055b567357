"""rig.landing_trace: which landings the firmware traces at every tick, and when the rig says so;
rig.telemetry_file: complete Parquet parts written as frames come."""

from __future__ import annotations

import errno
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from rig.landing_trace import LandingTrace
from rig.telemetry_file import TelemetryFile


class FakeClient:
    """Records the calls a plan's moves lead to, in order."""

    def __init__(self):
        self.calls = []

    def move_together(self, targets, then_wait_s=None):
        self.calls += [("move", axis) for axis in targets]
        return dict.fromkeys(targets, 1)

    def wait_together(self, axes, timeout_s=30.0):
        self.calls += [("done", axis) for axis in axes]
        return dict.fromkeys(axes)

    def check_move(self, axis, read_at=None):
        self.calls.append(("check", axis, read_at))

    def set_telemetry_rate(self, divider, landing=0):
        self.calls.append(("rate", divider, landing))

    def ping(self):
        return 42


class FakeSensor:
    def read(self, axis, at_tick):
        return 0.0


def step(trace: LandingTrace, reference, axes=("X", "Y")) -> None:
    """One fig11 step: move every axis, wait for each, read the reference of each."""
    for axis in axes:
        trace.move(axis, 1e-3)
    for axis in axes:
        trace.wait_done(axis)
    for axis in axes:
        reference.read(axis, 100)


def test_every_landing_is_traced_by_the_firmware_with_one_command():
    client = FakeClient()
    trace = LandingTrace(client, every=1, divider=490)
    reference = trace.reference(FakeSensor())
    trace.move_and_wait("X", 0.0)
    for _ in range(5):
        step(trace, reference)
    rates = [c for c in client.calls if c[0] == "rate"]
    assert rates == [("rate", 490, 1)]  # the overview, and every tick while a landing settles
    assert client.calls[0] == ("rate", 490, 1)  # before the first move
    assert trace.ping() == 42  # everything else is the client's


def test_the_first_and_every_nth_landing_are_traced():
    client = FakeClient()
    trace = LandingTrace(client, every=3, divider=490)
    reference = trace.reference(FakeSensor())
    trace.move_and_wait("X", 0.0)  # a zeroing move, never scored: traced, as the next one is the first landing
    assert client.calls == [("rate", 490, 1), ("move", "X"), ("done", "X")]
    client.calls.clear()
    for _ in range(7):
        step(trace, reference)
    rates = [(i, c[2]) for i, c in enumerate(client.calls) if c[0] == "rate"]
    assert [landing for _, landing in rates] == [0, 1, 0, 1]
    steps_begun = [client.calls[:i].count(("move", "X")) for i, _ in rates]
    assert steps_begun == [1, 3, 4, 6]  # step 0 on from the start, off for 1, on for 3, off for 4, on for 6
    for i, _ in rates:  # each set before the step's first move, never between its moves
        assert client.calls[i + 1] == ("move", "X") and client.calls[i - 1] == ("done", "Y")


def test_a_plan_that_sets_its_own_rate_keeps_the_landings_traced():
    client = FakeClient()
    trace = LandingTrace(client, every=1, divider=490)
    reference = trace.reference(FakeSensor())
    trace.set_telemetry_rate(1)  # the profile plan: every sample while it moves
    step(trace, reference, axes=("X",))
    trace.set_telemetry_rate(490)
    assert client.calls == [("rate", 490, 1), ("rate", 1, 1), ("move", "X"), ("done", "X"), ("rate", 490, 1)]


def test_landing_trace_zero_never_traces_a_landing():
    client = FakeClient()
    trace = LandingTrace(client, every=0, divider=490)
    reference = trace.reference(FakeSensor())
    for _ in range(3):
        step(trace, reference)
    assert [c for c in client.calls if c[0] == "rate"] == [("rate", 490, 0)]


def test_check_move_is_told_the_tick_the_reference_read_the_axis_at_since_its_move():
    client = FakeClient()
    trace = LandingTrace(client, every=0, divider=490)
    reference = trace.reference(FakeSensor())
    trace.move_together({"X": 1e-3, "Y": 2e-3})
    trace.wait_together(["X", "Y"])
    reference.read("X", 300)
    trace.check_move("X")
    trace.check_move("Y")  # not read since its move: the client checks afresh
    trace.move("X", 0.0)
    trace.check_move("X")  # the reading before this move does not count for it
    assert [c for c in client.calls if c[0] == "check"] == [("check", "X", 300), ("check", "Y", None), ("check", "X", None)]


def test_telemetry_file_writes_complete_parts_as_frames_come(tmp_path):
    path = tmp_path / "telemetry-pid.parquet"
    out = TelemetryFile(path, row_group=100)
    for start in range(0, 250, 50):
        ticks = np.arange(start, start + 50, dtype=np.uint64)
        out.write({"tick": ticks, "X.reference": ticks * 1e-9})
        assert out.rows == (start + 50) // 100 * 100  # written once a part's worth waits
        if out.rows:  # what is written is readable now, before close (a run killed here keeps it)
            np.testing.assert_array_equal(pq.read_table(path).column("tick").to_numpy(), np.arange(out.rows))
    out.close()
    assert sorted(p.name for p in path.iterdir()) == ["part-00000.parquet", "part-00001.parquet", "part-00002.parquet"]
    assert pq.read_table(path).num_rows == 250 and pd.read_parquet(path)["tick"].tolist() == list(range(250))
    uneven = TelemetryFile(tmp_path / "uneven.parquet", row_group=100)
    for start in range(0, 250, 70):  # batches as a port hands them: the parts are cut at 100 all the same
        uneven.write({"tick": np.arange(start, min(start + 70, 250), dtype=np.uint64)})
    uneven.close()
    sizes = [pq.read_metadata(p).num_rows for p in sorted((tmp_path / "uneven.parquet").iterdir())]
    assert sizes == [100, 100, 50]


def test_a_part_the_disk_could_not_take_leaves_the_parts_before_it_readable(tmp_path, monkeypatch):
    path = tmp_path / "telemetry-pid.parquet"
    out = TelemetryFile(path, row_group=100)
    out.write({"tick": np.arange(100, dtype=np.uint64)})
    real_write = pq.write_table

    def disk_full(table, where, **kwargs):
        Path(where).write_bytes(b"PAR1 half a file")  # what a full disk leaves of a part
        raise OSError(errno.ENOSPC, "No space left on device", str(where))

    monkeypatch.setattr(pq, "write_table", disk_full)
    with pytest.raises(OSError, match="No space"):
        out.write({"tick": np.arange(100, 200, dtype=np.uint64)})
    monkeypatch.setattr(pq, "write_table", real_write)
    assert pd.read_parquet(path)["tick"].tolist() == list(range(100))  # the half-written part is not read
