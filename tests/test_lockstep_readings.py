"""In lockstep the simulator's SIM_CLOCK answer (sent after everything the stage sent before
it) stands in for the PING of check_move and the STATUS_REQUEST that confirms a MOVE_DONE:
the same evidence, without round trips of their own. Where it does not cover a done (it
came before the done), the client asks as before; a done it shows to be foreign is refused.
The simulator's own frames are guarded like the stage's: another host's SIM_CONTROL, a SIM_CLOCK
the simulator cannot have sent, and a frozen simulator that another node says still runs."""

from __future__ import annotations

import time

import can
import pytest
from can.interfaces.virtual import VirtualBus

from drivers import ForeignNode, StageClient, StageTimeout, protocol
from plant_sim.bench.in_process import InProcessStage
from plant_sim.bench import sim_protocol
from rig.lockstep import SLOWEST, LockstepClock
from rig.testing.waiting import wait_for
from rig.testing.virtual import virtual_channel, virtual_stage
from tests.test_bus_trust import assert_foreign, forged_done, pings_sent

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
    heard = client.frames_heard()
    for m in forged_done(0, seq, 12345, clock.tick, settle_ticks=0):  # here before any grant: the client takes it
        bus.send(m)
    wait_for(lambda: client.frames_heard() >= heard + 2, 5, "the forged done routed")
    with pytest.raises(ForeignNode) as err:
        client.wait_done("X")
    assert_foreign(err, f"seq {seq}", "while the stage still moves it", "stage tick")
    assert sent(reader, STATUS_REQUEST) == 1


def test_a_forged_done_that_a_later_clock_reading_shows_busy_is_refused_without_a_status_request(lockstep):
    _, client, clock, reader, bus = lockstep
    client.set_profile("X", 0.5, 1e-3)
    seq = client.move("X", 30e-3)
    heard = client.frames_heard()
    for m in forged_done(0, seq, 12345, clock.tick, settle_ticks=0):
        bus.send(m)
    wait_for(lambda: client.frames_heard() >= heard + 2, 5, "the forged done routed")
    clock.run_to_trace_row(clock.tick + 1000)  # its answer comes after the forged done, the axis still moving
    sent(reader, STATUS_REQUEST)
    with pytest.raises(ForeignNode) as err:
        client.wait_done("X")
    assert_foreign(err, f"seq {seq}", "while the stage still moves it", "a later reading")
    assert sent(reader, STATUS_REQUEST) == 0


class SwapsASecondHalf(VirtualBus):
    """A link that loses the stage's first MOVE_DONE_TIME, and another node's, with a shorter settle
    time, that comes right after the simulator's next SIM_CLOCK: a lone second half."""

    def __init__(self, channel: str):
        super().__init__(channel=channel)
        self.lost: dict | None = None  # the stage's own second half
        self._forged: can.Message | None = None
        self._held: list[can.Message] = []

    def _recv_internal(self, timeout):
        if self._held:
            return self._held.pop(0), False
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None and msg.arbitration_id == protocol.message("MOVE_DONE_TIME").frame_id and self.lost is None:
            self.lost = protocol.decode(msg)[1]
            self._forged = protocol.encode("MOVE_DONE_TIME", scaling=False, seq_low=self.lost["seq_low"],
                                           settle_ticks=self.lost["settle_ticks"] - 1000, tick=self.lost["tick"])
            return None, False
        if msg is not None and msg.arbitration_id == sim_protocol.CLOCK.frame_id and self._forged is not None:
            self._held, self._forged = [self._forged], None
        return msg, filtered


def test_a_second_half_after_a_sim_clock_pairs_with_no_done_before_it():
    """A pair's halves come back to back, and the simulator's SIM_CLOCK only between batches of
    the stage's frames: a second half after it is not the stage's, though no other frame of the
    stage came between. The done is asked for again, and the stage's own is the one returned."""
    channel = virtual_channel("swapped-half")
    with InProcessStage(channel=channel, seed=0):
        bus = SwapsASecondHalf(channel)
        client = StageClient(bus, timeout=0.3)
        try:
            clock = LockstepClock(client)
            clock.start()
            client.before_blocking = clock.run_to_event
            done = client.move_and_wait("X", 1e-3)
            assert bus.lost is not None and bus._forged is None  # the stage's half was lost, the forged one came
            assert done.settle_ticks == bus.lost["settle_ticks"]  # the stage's own, replayed, not the forged one
        finally:
            client.close()
            bus.shutdown()


# ---- a second node speaking for the simulator, or to it ----------------------------------

class Answering(can.Listener):
    """A second node that answers each of the rig's SIM_CONTROLs with a SIM_CLOCK of its own."""

    def __init__(self, bus: can.BusABC, **answer):
        self.bus, self.answer = bus, answer

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == sim_protocol.CONTROL.frame_id:
            self.bus.send(sim_protocol.encode(sim_protocol.CLOCK, seq=sim_protocol.decode(msg)["seq"], **self.answer))


def answering(forger: can.BusABC, **answer) -> can.Notifier:
    return can.Notifier(forger, [Answering(forger, **answer)], timeout=0.05)


def test_another_hosts_sim_control_is_a_foreign_node(lockstep):
    _, client, clock, _, forger = lockstep
    client.move_and_wait("X", 1e-3)
    forger.send(sim_protocol.encode(sim_protocol.CONTROL, seq=48879, lockstep=1, reset=1, until=0))  # wipes the stage
    with pytest.raises(ForeignNode) as err:
        wait_for(lambda: client.move_and_wait("X", 2e-3) and None, 5, "a call that raises")
    assert_foreign(err, "SIM_CONTROL", "reset")
    with pytest.raises(ForeignNode):
        clock.run_to_event(1.0)


def test_a_sim_clock_at_a_tick_the_simulator_cannot_be_at_is_a_foreign_node(lockstep):
    sim, client, clock, _, forger = lockstep
    client.move("X", 1e-3)
    sim._stop.set()
    sim._thread.join(5)  # the simulator answers nothing more: the forger's answer is the one that comes
    notifier = answering(forger, lockstep=1, tick=sim_protocol.UNTIL_MAX - 4)
    try:
        with pytest.raises(ForeignNode) as err:
            clock.run_to_event(1.0)
        assert_foreign(err, "SIM_CLOCK", "not the simulator's")
    finally:
        notifier.stop()


def test_a_second_different_answer_to_one_sim_control_is_a_foreign_node(lockstep):
    _, client, clock, _, forger = lockstep
    client.move("X", 1e-3)
    clock.run_to_event(0.001)  # answered by the simulator
    forger.send(sim_protocol.encode(sim_protocol.CLOCK, seq=clock._seq, lockstep=1, tick=clock.tick + 5))
    with pytest.raises(ForeignNode) as err:
        wait_for(lambda: client.wait_done("X") and None, 5, "a call that raises")
    assert_foreign(err, "a second, different SIM_CLOCK")


def test_a_frozen_simulator_is_a_timeout_though_another_node_says_it_still_runs(lockstep):
    sim, client, clock, _, forger = lockstep
    client.timeout, client.retries = 0.2, 1  # (the client's silence limit: 0.4 s)
    client.move("X", 20e-3)
    sim._stop.set()
    sim._thread.join(5)  # frozen: it answers nothing any more
    notifier = answering(forger, lockstep=1, running=1, tick=clock.tick)  # "still running", to every resend
    try:
        start = time.monotonic()
        with pytest.raises(StageTimeout) as err:
            clock.run_to_event(2.0)
        assert "frozen" in str(err.value)
        assert time.monotonic() - start < 0.4 + 2.0 / SLOWEST + 1.0  # the silence limit, and the grant at the slowest
    finally:
        notifier.stop()
