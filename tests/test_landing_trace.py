"""rig.landing_trace: which steps get full-rate telemetry, and when the rate changes;
rig.telemetry_file: frames appended in row groups."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from rig.landing_trace import LandingTrace
from rig.telemetry_file import TelemetryFile


class FakeClient:
    """Records the calls a plan's moves lead to, in order."""

    def __init__(self):
        self.calls = []

    def move(self, axis, target_m):
        self.calls.append(("move", axis))
        return 1

    def wait_done(self, axis, timeout_s=30.0):
        self.calls.append(("done", axis))

    def set_telemetry_rate(self, divider):
        self.calls.append(("rate", divider))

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


def test_the_first_and_every_nth_landing_are_traced_from_the_move_to_the_score():
    client = FakeClient()
    trace = LandingTrace(client, every=3, divider=490)
    reference = trace.reference(FakeSensor())
    trace.move_and_wait("X", 0.0)  # a zeroing move, never scored: traced, as the next one is the first landing
    assert client.calls == [("move", "X"), ("rate", 1), ("done", "X")]
    client.calls.clear()
    for _ in range(7):
        step(trace, reference)
    rates = [(i, c[1]) for i, c in enumerate(client.calls) if c[0] == "rate"]
    # step 0 (still at full rate from the zeroing move) back to 490 after its two scores;
    # steps 3 and 6 raised right after their first move and lowered after their last score
    assert [r for _, r in rates] == [490, 1, 490, 1, 490]
    steps_begun = [client.calls[:i].count(("move", "X")) for i, _ in rates]
    assert steps_begun == [1, 4, 4, 7, 7]  # steps 0, 3 and 6 (counting from 0)
    assert client.calls[rates[1][0] - 1] == ("move", "X") and client.calls[rates[1][0] + 1] == ("move", "Y")
    assert client.calls[rates[2][0] - 1] == ("done", "Y")  # lowered on the score, before the next step's move
    assert trace.ping() == 42  # everything else is the client's


def test_a_plan_that_sets_its_own_rate_keeps_it():
    client = FakeClient()
    trace = LandingTrace(client, every=1, divider=490)
    reference = trace.reference(FakeSensor())
    trace.set_telemetry_rate(1)  # the profile plan: every sample while it moves
    step(trace, reference, axes=("X",))
    trace.set_telemetry_rate(490)
    assert client.calls == [("rate", 1), ("move", "X"), ("done", "X"), ("rate", 490)]


def test_landing_trace_zero_never_changes_the_rate():
    client = FakeClient()
    trace = LandingTrace(client, every=0, divider=490)
    reference = trace.reference(FakeSensor())
    for _ in range(3):
        step(trace, reference)
    assert not any(c[0] == "rate" for c in client.calls)


def test_telemetry_file_appends_row_groups_as_frames_come(tmp_path):
    path = tmp_path / "telemetry-pid.parquet"
    out = TelemetryFile(path, row_group=100)
    for start in range(0, 250, 50):
        ticks = np.arange(start, start + 50, dtype=np.uint64)
        out.write({"tick": ticks, "X.reference": ticks * 1e-9})
        assert out.rows == (start + 50) // 100 * 100  # written once a row group's worth waits
    out.close()
    parquet = pq.ParquetFile(path)
    assert parquet.metadata.num_row_groups == 3 and parquet.metadata.num_rows == 250
    np.testing.assert_array_equal(parquet.read().column("tick").to_numpy(), np.arange(250))
