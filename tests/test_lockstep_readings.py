"""In lockstep the simulator's SIM_CLOCK answer (sent after everything the stage sent before
it) stands in for the PING of check_move and the STATUS_REQUEST that confirms a MOVE_DONE:
the same evidence, without round trips of their own. Where it does not cover a done (it
came before the done), the client asks as before; a done it shows to be foreign is refused."""

from __future__ import annotations

import can
import pytest

from drivers import ForeignNode, protocol
from rig.lockstep import LockstepClock
from rig.testing.virtual import virtual_stage
from tests.test_bus_trust import assert_foreign, forged_done, pings_sent, wait_for_frame

STATUS_REQUEST = protocol.message("STATUS_REQUEST").frame_id


@pytest.fixture
def lockstep():
    with virtual_stage("lockstep-readings") as (sim, client, reader, bus):
        clock = LockstepClock(client)
        clock.start()
        client.before_blocking = clock.run_to_event
        forger = can.Bus(interface="virtual", channel=sim.channel)  # a second node (the tap does not hear its own bus)
        try:
            yield sim, client, clock, reader, forger
        finally:
            forger.shutdown()


def sent(reader: can.BufferedReader, frame_id: int) -> int:
    n = 0
    while (msg := reader.get_message(0.05)) is not None:
        n += msg.arbitration_id == frame_id
    return n


def test_a_done_and_its_check_cost_no_status_request_and_no_ping_in_lockstep(lockstep):
    _, client, clock, reader, _ = lockstep
    client.move_and_wait("X", 1e-3)
    client.move_together({"X": 2e-3, "Y": -1e-3})
    results = client.wait_together(["X", "Y"])
    assert sent(reader, STATUS_REQUEST) == 0
    clock.run_to_trace_row(max(r.tick for r in results.values()) + 4900)  # the dwell, as the plans read it
    pings_sent(reader)
    client.check_move("X", read_at=clock.tick - 1)
    client.check_move("Y", read_at=clock.tick - 1)
    assert pings_sent(reader) == 0
    client.check_move("X", read_at=clock.tick + 10_000)  # further than any reading went: asked afresh
    assert pings_sent(reader) == 1


def test_a_done_that_came_after_the_last_clock_reading_is_confirmed_by_a_status_request(lockstep):
    _, client, clock, reader, bus = lockstep
    client.set_profile("X", 0.5, 1e-3)  # 30 s of stage time
    seq = client.move("X", 30e-3)
    sent(reader, STATUS_REQUEST)
    for m in forged_done(0, seq, 12345, clock.tick, settle_ticks=0):  # here before any grant: the client takes it
        bus.send(m)
    wait_for_frame(reader, "MOVE_DONE_TIME")
    with pytest.raises(ForeignNode) as err:
        client.wait_done("X")
    assert_foreign(err, f"seq {seq}", "while the stage still moves it", "stage tick")
    assert sent(reader, STATUS_REQUEST) == 1


def test_a_forged_done_that_a_later_clock_reading_shows_busy_is_refused_without_a_status_request(lockstep):
    _, client, clock, reader, bus = lockstep
    client.set_profile("X", 0.5, 1e-3)
    seq = client.move("X", 30e-3)
    for m in forged_done(0, seq, 12345, clock.tick, settle_ticks=0):
        bus.send(m)
    wait_for_frame(reader, "MOVE_DONE_TIME")
    clock.run_to_trace_row(clock.tick + 1000)  # its answer comes after the forged done, the axis still moving
    sent(reader, STATUS_REQUEST)
    with pytest.raises(ForeignNode) as err:
        client.wait_done("X")
    assert_foreign(err, f"seq {seq}", "while the stage still moves it", "a later reading")
    assert sent(reader, STATUS_REQUEST) == 0
