"""The drivers trust only what one stage could have sent (issue 9): forged answers from a
second node, a second stage, clock jumps, an emergency stop in the dwell, telemetry tick
glitches. Over the real drivers and the simulated stage on python-can's virtual bus."""

from __future__ import annotations

import os
import threading

import can
import numpy as np
import pytest

from drivers import AxisState, ErrorCode, ForeignNode, StageFault, TelemetryGap, TelemetryHistory, protocol
from drivers.protocol.telemetry import encode_frames
from drivers.router import ANSWER_GRACE_S, FrameRouter
from drivers.telemetry import MAX_WAIT_S
from tests.telemetry_frames import telemetry_columns
from plant_sim.bench.in_process import InProcessStage
from rig.testing.virtual import virtual_stage
from test_plans.base import PlanContext
from test_plans.random_positions import RandomPositions

FORGED_UM = 5091.0


def frame(name: str, **fields) -> can.Message:
    return protocol.encode(name, scaling=False, **fields)


def forged_done(axis: int, seq: int, position: int, tick: int, settle_ticks: int = 5) -> list[can.Message]:
    return [frame("MOVE_DONE", axis=axis, seq=seq, fine_tune_loops=0, stopped=0, position=position),
            frame("MOVE_DONE_TIME", seq_low=seq & 0xFF, settle_ticks=settle_ticks, tick=tick & protocol.CLOCK_MASK)]


def wait_for_frame(reader: can.BufferedReader, name: str, timeout_s: float = 10.0) -> dict:
    """The next frame called `name` the tap records (its fields)."""
    wanted = protocol.message(name).frame_id
    while (msg := reader.get_message(timeout_s)) is not None:
        if msg.arbitration_id == wanted:
            return protocol.decode(msg)[1]
    raise AssertionError(f"no {name} on the bus")


class Forger(can.Listener):
    """A second node that answers every MOVE of the client at once, as if it were the stage:
    ACK, then a done 5091 um off at the last stage clock it heard."""

    def __init__(self, bus: can.BusABC, ack: bool = True):
        self.bus, self.ack, self.clock, self.answered = bus, ack, 0, threading.Event()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == protocol.message("PONG").frame_id:
            self.clock = protocol.decode(msg)[1]["tick"]
        if msg.arbitration_id != protocol.message("MOVE").frame_id:
            return
        f = protocol.decode(msg)[1]
        out = [frame("ACK", command=msg.arbitration_id, seq=f["seq"], code=0, axis=f["axis"])] if self.ack else []
        out += forged_done(f["axis"], f["seq"], f["target"] + round(FORGED_UM / 0.2), self.clock + 10)
        for m in out:
            self.bus.send(m)
        self.answered.set()


@pytest.fixture
def bench():
    with virtual_stage("trust") as parts:
        yield parts


def assert_foreign(err: pytest.ExceptionInfo, *words: str) -> None:
    text = str(err.value)
    assert text.startswith("another node answers on the stage's IDs: "), text
    assert all(w in text for w in words), text


# ---- forged answers --------------------------------------------------------------
def test_a_node_answering_moves_for_the_stage_stops_the_client_before_any_result(bench):
    sim, client, _, _ = bench
    forger_bus = can.Bus(interface="virtual", channel=sim.channel)
    forger = Forger(forger_bus)
    notifier = can.Notifier(forger_bus, [forger], timeout=0.05)
    try:
        with pytest.raises(ForeignNode) as err:
            client.move_and_wait("X", 2e-3)
        assert_foreign(err)
        assert forger.answered.is_set()
        with pytest.raises(ForeignNode):  # and every call after it
            client.ping()
    finally:
        notifier.stop()
        forger_bus.shutdown()


def test_a_forged_done_while_the_stage_still_moves_is_refused(bench):
    _, client, _, forger_bus = bench
    client.set_profile("X", 0.5, 1e-3)  # 30 s of stage time
    tick = client.ping()
    seq = client.move("X", 30e-3)
    for m in forged_done(0, seq, 12345, tick, settle_ticks=0):  # as plausible as it gets: at the last clock heard
        forger_bus.send(m)
    with pytest.raises(ForeignNode) as err:
        client.wait_done("X")
    assert_foreign(err, f"seq {seq}", "while the stage still moves it")


def test_a_done_whose_move_started_before_its_move_was_sent_is_refused(bench):
    _, client, _, forger_bus = bench
    client.set_profile("X", 0.5, 1e-3)
    tick = client.ping()
    seq = client.move("X", 30e-3)
    for m in forged_done(0, seq, 12345, tick + 10, settle_ticks=100_000):
        forger_bus.send(m)
    with pytest.raises(ForeignNode) as err:
        client.wait_done("X")
    assert_foreign(err, "before its MOVE was sent")


def test_an_ack_nobody_asked_for_and_a_done_nobody_commanded(bench):
    _, client, _, forger_bus = bench
    client.move_and_wait("X", 1e-3)
    forger_bus.send(frame("ACK", command=protocol.message("MOVE").frame_id, seq=4321, code=0, axis=0))
    with pytest.raises(ForeignNode) as err:
        client.check()
    assert_foreign(err, "ACK to MOVE seq 4321, which nobody sent")

    with virtual_stage("trust-done") as (_, client, _, forger_bus):
        client.move_and_wait("X", 1e-3)
        for m in forged_done(0, 999, 5000, client.ping()):
            forger_bus.send(m)
        with pytest.raises(ForeignNode) as err:
            client.check()
        assert_foreign(err, "seq 999, a move nobody commanded")


def test_another_hosts_commands_and_their_answers_are_no_forgery(bench):
    """A second host re-sends the client's MOVE (re-acked, its done replayed) and asks the
    stage itself: answers to frames someone did send."""
    _, client, reader, other = bench
    done = client.move_and_wait("X", 1e-3)
    other.send(protocol.encode("MOVE", axis="X", seq=done.seq, target=1e-3))  # the client's MOVE again
    other.send(frame("PING", seq=77))
    other.send(frame("STATUS_REQUEST", axis=1, seq=78))
    wait_for_frame(reader, "PONG")
    client.check()
    assert client.move_and_wait("X", 2e-3).seq != done.seq


def test_a_second_stage_on_the_bus_is_found_by_its_pongs(bench):
    sim, client, reader, _ = bench
    with InProcessStage(channel=sim.channel, seed=1), pytest.raises(ForeignNode) as err:
        client.ping()
        wait_for_frame(reader, "PONG")
        wait_for_frame(reader, "PONG")  # both stages have answered
        client.check()
    assert_foreign(err)  # whichever stage answers first, the other's PONG is a second one, or from another clock
    assert "a second PONG" in str(err.value) or "ran backwards" in str(err.value)


# ---- the stage clock --------------------------------------------------------------
def test_a_far_future_pong_is_refused_and_no_wait_grows_with_it(bench):
    _, client, reader, forger_bus = bench
    client.move_and_wait("X", 1e-3)
    while reader.get_message(0) is not None:  # what the tap heard so far
        pass
    forger_bus.send(frame("PING", seq=600))  # the forger asks, so the PONG is owed...
    wait_for_frame(reader, "PONG")
    forger_bus.send(frame("PONG", seq=600, tick=2 ** 47))  # ... but a second one, and from far ahead
    with pytest.raises(ForeignNode) as err:
        client.check()
    assert_foreign(err, "a second PONG")
    assert TelemetryHistory().timeout_for(2 ** 47) <= MAX_WAIT_S


def test_a_refused_pong_moves_no_clock():
    now = [0.0]
    router = FrameRouter(wall_clock=lambda: now[0])
    router.sent(frame("PING", seq=600))
    router.on_message_received(frame("PONG", seq=600, tick=1000))
    router.on_message_received(frame("PONG", seq=600, tick=2 ** 47))  # a second answer, from far ahead
    now[0] += ANSWER_GRACE_S + 0.1  # and no second PING comes to explain it
    with pytest.raises(ForeignNode, match="a second PONG"):
        router.check()
    assert router.clock == 1000  # the stage clock the drivers know did not jump with it


def test_the_clock_may_not_jump_further_than_wall_time_explains_nor_run_back():
    now = [0.0]
    router = FrameRouter(wall_clock=lambda: now[0])
    for seq, tick in ((1, 1000), (2, 2000)):
        router.sent(frame("PING", seq=seq))
        router.on_message_received(frame("PONG", seq=seq, tick=tick))
    router.check()
    now[0] += 1.0  # one second: at most 20000 s of stage time (plus the slack)
    router.sent(frame("PING", seq=3))
    router.on_message_received(frame("PONG", seq=3, tick=2 ** 47))
    with pytest.raises(ForeignNode, match="no stage clock runs that fast"):
        router.check()
    assert router.clock == 2000

    router = FrameRouter(wall_clock=lambda: now[0])
    router.sent(frame("PING", seq=1))
    router.on_message_received(frame("PONG", seq=1, tick=50_000))
    router.on_message_received(frame("STATUS", axis=0, state=0, faults=0, cycle=1, position=0))
    router.on_message_received(frame("STATUS_CLOCK", axis=0, cycle=1, rejected=0, tick=40_000))
    with pytest.raises(ForeignNode, match="ran backwards"):
        router.check()


def test_halves_pair_only_back_to_back():
    router = FrameRouter()
    router.sent(frame("PING", seq=1))
    router.on_message_received(frame("PONG", seq=1, tick=100))
    router.sent(frame("MOVE", axis=0, seq=9, target=1000))
    router.on_message_received(frame("MOVE_DONE", axis=0, seq=9, fine_tune_loops=0, stopped=0, position=999))
    router.on_message_received(frame("PUSHED", axis=1, position=3))  # a frame between: the pair is broken
    router.on_message_received(frame("MOVE_DONE_TIME", seq_low=9, settle_ticks=50, tick=200))
    router.on_message_received(frame("STATUS", axis=0, state=0, faults=0, cycle=4, position=999))
    router.on_message_received(frame("STATUS_CLOCK", axis=1, cycle=4, rejected=0, tick=210))  # another axis
    router.check()
    assert router.done == {} and router.status == {}


# ---- emergency stop in the dwell -----------------------------------------------------
class EstopInTheDwell:
    """The reference sensor of a plan context; while the plan reads target `index`'s
    reference (in its dwell), another host presses ESTOP."""

    def __init__(self, sim, host_bus, reader, index: int | None):
        self.sim, self.host, self.reader, self.index, self.reads = sim, host_bus, reader, index, 0

    def read(self, axis: str, at_tick: int) -> float:
        if self.reads == self.index:
            while self.reader.get_message(0) is not None:
                pass
            self.host.send(frame("ESTOP", seq=4242))
            assert wait_for_frame(self.reader, "FAULT")["state"] == AxisState.ESTOP
        self.reads += 1
        return self.sim.call(lambda stage: stage.reference_m(axis))


def test_an_estop_in_the_dwell_records_nothing_for_that_target_and_resume_measures_it(bench):
    sim, client, reader, host = bench
    plan, rows = RandomPositions(), []
    options = plan.defaults | {"count": 3}

    def context(reference, done=frozenset()):
        return PlanContext(client=client, reference=reference, controller="smc-ft", seed=5, options=options,
                           record_target=rows.append, done=set(done))

    with pytest.raises(StageFault) as err:
        plan.run(context(EstopInTheDwell(sim, host, reader, index=1)))
    assert "emergency stop at stage tick" in str(err.value) and err.value.tick > 0
    assert [r["index"] for r in rows] == [0]  # nothing for the target in whose dwell it came
    client.clear("X")
    client.clear("Y")
    plan.run(context(EstopInTheDwell(sim, host, reader, index=None), done={("X", 0)}))  # resume
    assert [r["index"] for r in rows] == [0, 0, 1, 2]  # target 0 replayed (the runner checks it against its row)
    assert all(r["pass"] for r in rows)


def pings_sent(reader: can.BufferedReader) -> int:
    pings = 0
    while (msg := reader.get_message(0.05)) is not None:
        pings += msg.arbitration_id == protocol.message("PING").frame_id
    return pings


def test_check_move_takes_a_pong_from_the_reading_on_for_its_round_trip_and_asks_afresh_otherwise(bench):
    sim, client, reader, host = bench
    before_move = client.ping()
    client.move_and_wait("X", 1e-3)
    pings_sent(reader)
    client.check_move("X", read_at=before_move)  # that PONG came before the move began: not evidence
    assert pings_sent(reader) == 1
    read_at = client.ping()
    pings_sent(reader)
    client.check_move("X", read_at=read_at)
    assert pings_sent(reader) == 0
    client.check_move("X", read_at=read_at + 10_000)  # read later than the stage had come to then
    assert pings_sent(reader) == 1


def test_a_clock_reading_that_reached_the_tick_asked_about_is_used_without_a_round_trip(bench):
    """StageClient.clock_reaching (the telemetry's check of frames stamped ahead): the last
    PONG's clock when it reached the tick; a PING otherwise."""
    _, client, reader, _ = bench
    clock = client.ping()
    pings_sent(reader)
    assert client.clock_reaching(clock) == clock and client.clock_reaching(clock - 100) == clock
    assert pings_sent(reader) == 0
    assert client.clock_reaching(clock + 10 ** 9) >= clock  # not reached: read afresh
    assert pings_sent(reader) == 1


def test_an_estop_before_the_reading_is_caught_on_the_pong_that_came_after_it(bench):
    sim, client, reader, host = bench
    client.move_and_wait("X", 1e-3)
    host.send(frame("ESTOP", seq=4243))
    assert wait_for_frame(reader, "FAULT")["state"] == AxisState.ESTOP
    read_at = client.ping()  # the stage answers in order: its FAULT came before this PONG
    pings_sent(reader)
    with pytest.raises(StageFault):
        client.check_move("X", read_at=read_at)
    assert pings_sent(reader) == 0


# ---- telemetry ----------------------------------------------------------------------
def test_a_telemetry_frame_whose_tick_does_not_fit_is_dropped_and_counted(telemetry_pty):
    reader, port = telemetry_pty
    ticks = list(range(0, 49 * 40, 49))
    ticks[10] = 2 ** 40  # CRC-valid, one frame in its place
    ticks[20] = 5  # and one from the past
    os.write(port, encode_frames(telemetry_columns(ticks), first_seq=0))
    frame = reader.sample_at(49 * 30, timeout_s=5)
    assert frame["tick"] == 49 * 30
    assert reader.counters.ticks_rejected == 2 and reader.counters.frames_lost == 0
    assert reader.at(49 * 10 + 20, "X.reference") == pytest.approx((49 * 10 + 20) * 1e-9)  # from its neighbours


@pytest.mark.parametrize("lead", [0, 2, 450])
def test_a_stream_stamped_ahead_by_less_than_a_period_is_caught_on_the_frame_held_back(telemetry_pty, lead):
    """In lockstep the stage's clock stops just past the frame after the reading's, which the
    reader holds back: that frame counts for the check (hostile round 5, F3: a stream 450 ticks
    ahead at frames every 490 was read 46 ms early and passed)."""
    from drivers import TelemetryUntrusted

    reader, port = telemetry_pty
    clock = 490 * 20 + 1  # the stage ran to just past its frame at 490 * 20
    reader.stage_clock = lambda reaching: clock
    os.write(port, encode_frames(telemetry_columns([t + lead for t in range(0, clock, 490)]), first_seq=0))
    if lead == 0:
        assert reader.at(490 * 19, "X.reference") == pytest.approx((490 * 19 + lead) * 1e-9)
    else:
        with pytest.raises(TelemetryUntrusted, match=f"ahead of the stage's clock by {lead - 1} ticks"):
            reader.at(490 * 19, "X.reference")


def history_of(frames: np.ndarray) -> TelemetryHistory:
    history = TelemetryHistory()
    history.add(frames)
    return history


def decoded(ticks) -> np.ndarray:
    from drivers.protocol.telemetry import TelemetryDecoder

    return TelemetryDecoder().feed(encode_frames(telemetry_columns(ticks), first_seq=0))


def test_a_gap_where_the_stage_changed_its_rate_is_no_loss():
    """Every tick while a landing settles, the overview (here every 490) elsewhere: seq runs on.
    Here one landing ends at 1099 and the next begins right after the overview frame at 1470."""
    telemetry = history_of(decoded([*range(1000, 1100), 1470, *range(1471, 1500)]))
    assert telemetry.at(1300, "X.reference") == pytest.approx(1300e-9)
    assert telemetry.sample_at(1101)["tick"] == 1470


def test_a_reading_never_comes_from_a_frame_far_from_its_tick():
    ticks = list(range(0, 4900, 49)) + [2 ** 40]  # a glitch no reader filtered: the last frame
    telemetry = history_of(decoded(ticks))
    assert telemetry.at(980, "X.reference") == pytest.approx(980e-9)
    with pytest.raises(TelemetryGap, match="no telemetry near stage tick 9800"):
        telemetry.at(9800, "X.reference")  # would have been the glitch's, 2**40 ticks off
    frames = decoded(range(0, 9800, 49))
    telemetry = history_of(np.concatenate([frames[:50], frames[100:]]))  # 50 frames lost in between: a gap in seq
    with pytest.raises(TelemetryGap):
        telemetry.at(3500, "X.reference")
    assert telemetry.at(4900 + 49 * 3 + 7, "X.reference") == pytest.approx((4900 + 49 * 3 + 7) * 1e-9)


# ---- another host commanding the stage ---------------------------------------------
def test_a_move_another_host_stopped_is_no_measurement(bench):
    from drivers import MoveStopped

    _, client, _, other_host = bench
    client.set_profile("X", 0.5, 1e-3)  # a long move: the STOP surely lands in it
    seq = client.move("X", 20e-3)
    other_host.send(protocol.encode("STOP", axis=protocol.NO_AXIS, seq=4321))
    with pytest.raises(MoveStopped) as err:
        client.wait_done("X")
    assert f"seq {seq}" in str(err.value) and "did not send" in str(err.value)


def test_another_hosts_controller_change_before_the_move_is_not_scored(bench):
    """A lasting change (the controller, a gain, the zero) made while the axis was idle makes every
    later move of it another host's doing (hostile round 5, F1: an smc run that ran smc-ft passed)."""
    from drivers import ForeignCommand

    _, client, reader, other_host = bench
    client.set_controller("X", "smc")
    other_host.send(frame("CONTROLLER", axis=0, seq=777, controller=protocol.CONTROLLERS["smc-ft"]))
    wait_for_frame(reader, "ACK")
    client.move_and_wait("X", 1e-3)
    with pytest.raises(ForeignCommand, match=r"CONTROLLER \(seq 777\) to the stage .* before this rig measured"):
        client.check_move("X")
    client.move_and_wait("Y", 1e-3)
    client.check_move("Y")  # the other axis was not touched


def test_another_host_resending_a_move_the_stage_refused_is_not_scored(bench):
    """The stage does a resend of a MOVE it had refused: the resend is another host's command
    like any other (hostile round 5, F2: it moved the axis in the dwell and the row was written)."""
    from drivers import ForeignCommand

    _, client, reader, other_host = bench
    refused = frame("MOVE", axis=1, seq=888, target=round(45e-3 / protocol.COUNT_M))  # beyond travel: refused
    other_host.send(refused)
    assert wait_for_frame(reader, "ACK")["code"] == ErrorCode.BEYOND_TRAVEL
    client.move_and_wait("Y", 1e-3)
    other_host.send(refused)
    wait_for_frame(reader, "ACK")
    with pytest.raises(ForeignCommand, match=r"MOVE \(seq 888\)"):
        client.check_move("Y")


def test_a_move_this_client_stopped_ends_as_stopped(bench):
    _, client, _, _ = bench
    client.set_profile("X", 0.5, 1e-3)
    client.move("X", 20e-3)
    client.stop("X")
    assert client.wait_done("X").stopped


def test_another_hosts_move_during_the_dwell_is_not_scored(bench):
    from drivers import ForeignCommand

    _, client, reader, other_host = bench
    client.move_and_wait("X", 1e-3)
    other_host.send(frame("MOVE", axis=0, seq=999, target=5e-3))
    wait_for_frame(reader, "ACK")
    with pytest.raises(ForeignCommand) as err:
        client.check_move("X")
    assert "MOVE (seq 999)" in str(err.value)
    client.check_move("Y")  # the other axis was not touched
