"""The simulated firmware's CAN interface, frame by frame (no bus, no threads). The protocol's
rules hold for both simulated stages (the DC one and the stepper one): `node` is each in turn;
tests of what only the DC stage has (its controllers' gains, the open-loop drive) take "dc" only."""

from __future__ import annotations

import itertools

import can
import pytest

from drivers import protocol
from drivers.protocol import AxisState, ErrorCode
from plant_sim.bench.can_node import StageNode
from plant_sim.model import Stage
from plant_sim.model.stepper import StepperStage

STAGES = {"dc": Stage, "stepper": StepperStage}
DC_ONLY = pytest.mark.parametrize("node", ["dc"], indirect=True)


@pytest.fixture(params=list(STAGES))
def node(request):
    return StageNode(STAGES[request.param](seed=0))


def answers(node, frame):
    return [(protocol.decode(f)[0].name, protocol.decode(f)[1]) for f in node.handle(frame)]


def ack_code(node, frame):
    (name, fields), = [a for a in answers(node, frame) if a[0] == "ACK"]
    assert fields["command"] == frame.arbitration_id
    return ErrorCode(fields["code"])


def run_until_done(node, axis="X"):
    for _ in range(1000):
        events = node.stage.run(1000, stop_on_event=True)
        frames = node.event_frames(events)
        if frames:
            return [protocol.decode(f) for f in frames]
    raise AssertionError("no event")


def test_a_move_is_acked_then_reported_done_in_two_frames(node):
    assert ack_code(node, protocol.encode("MOVE", axis="X", seq=7, target=1e-3)) == ErrorCode.OK
    (done, first), (timing, second) = run_until_done(node)
    assert (done.name, timing.name) == ("MOVE_DONE", "MOVE_DONE_TIME")
    assert first["seq"] == 7 and second["seq_low"] == 7 and abs(first["position"] - 5000) <= 9
    assert second["tick"] == node.stage.tick - 1 and second["settle_ticks"] > 0  # the sample it happened in


@pytest.mark.parametrize("frame, code", [
    (can.Message(arbitration_id=0x020, data=b"\x00\x01\x00", is_extended_id=False), ErrorCode.BAD_LENGTH),
    (protocol.encode("MOVE", scaling=False, axis=5, seq=1, target=0), ErrorCode.UNKNOWN_AXIS),
    (protocol.encode("MOVE", axis="X", seq=1, target=45e-3), ErrorCode.BEYOND_TRAVEL),
    (protocol.encode("SMC_PARAM", axis="X", seq=1, param="d", value=float("nan")), ErrorCode.BAD_PARAMETER),
    (protocol.encode("SMC_PARAM", scaling=False, axis=0, seq=1, param=9, value=1.0), ErrorCode.BAD_PARAMETER),
    (protocol.encode("PID_PARAM", axis="X", seq=1, param="ki", value=0.0), ErrorCode.BAD_PARAMETER),
    (protocol.encode("CONTROLLER", scaling=False, axis=0, seq=1, controller=7), ErrorCode.BAD_PARAMETER),
    (protocol.encode("PROFILE", axis="X", seq=1, accel=6.0, vmax=0.01), ErrorCode.BAD_PARAMETER),
    (protocol.encode("OPEN_LOOP", axis="X", seq=1, volts=13.0, ticks=1), ErrorCode.BAD_PARAMETER),
    (protocol.encode("OPEN_LOOP", axis="X", seq=1, volts=1.0, ticks=0), ErrorCode.BAD_PARAMETER),
    (can.Message(arbitration_id=0x07F, data=bytes(8), is_extended_id=False), ErrorCode.UNKNOWN_COMMAND),
])
@DC_ONLY
def test_bad_commands_are_nacked_counted_and_change_nothing(node, frame, code):
    before = node.stage.status("X")
    rec_before = node.stage.axis_records()
    assert ack_code(node, frame) == code
    assert node.rejected == 1
    params = [n for n in rec_before.dtype.names if n in ("p1", "p2", "mu", "d", "kp", "ki", "kd", "accel", "vmax", "ctrl")]
    rec_after = node.stage.axis_records()
    assert all((rec_after[n] == rec_before[n]).all() for n in params)
    node.stage.run(2000)
    status = node.stage.status("X")
    assert status.state == AxisState.IDLE and status.position_counts == before.position_counts
    assert status.target_counts == before.target_counts


def test_a_nack_carries_the_seq_and_axis_of_the_command(node):
    (name, fields), = answers(node, protocol.encode("MOVE", axis="Y", seq=0xBEEF, target=45e-3))
    assert fields == {"command": 0x020, "seq": 0xBEEF, "code": ErrorCode.BEYOND_TRAVEL, "axis": 1}


def test_frames_that_are_not_ours_are_ignored(node):
    for frame in (can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False),
                  can.Message(arbitration_id=0x020, data=bytes(8), is_extended_id=True),
                  can.Message(arbitration_id=0x020, is_remote_frame=True, dlc=8, is_extended_id=False),
                  protocol.encode("ACK", command=0x20, seq=1, code=0, axis=0)):  # another node's
        assert node.handle(frame) == []
    assert node.ignored == 4 and node.rejected == 0


def test_a_repeated_move_is_reacked_not_done_again_and_replays_its_done(node):
    move = protocol.encode("MOVE", axis="X", seq=3, target=2e-3)
    assert ack_code(node, move) == ErrorCode.OK
    done = run_until_done(node)
    tick = node.stage.tick
    replies = answers(node, move)  # the host missed the ack and the done
    assert [name for name, _ in replies] == ["ACK", "MOVE_DONE", "MOVE_DONE_TIME"]
    assert replies[1][1] == done[0][1] and replies[2][1] == done[1][1]
    node.stage.run(3000)
    assert node.stage.status("X").state == AxisState.IDLE and node.stage.tick == tick + 3000
    assert node.event_frames(node.stage.run(20000, stop_on_event=True)) == []  # nothing was started again
    assert ack_code(node, protocol.encode("MOVE", axis="X", seq=4, target=2e-3)) == ErrorCode.OK  # a new seq is a new move
    assert node.stage.status("X").state == AxisState.MOVING


def test_status_request_answers_before_its_ack_and_ping_gets_the_clock(node):
    node.stage.run(1234)
    names = [name for name, _ in answers(node, protocol.encode("STATUS_REQUEST", axis="Y", seq=9))]
    assert names == ["STATUS", "STATUS_CLOCK", "ACK"]
    (name, fields), = answers(node, protocol.encode("PING", seq=5))
    assert name == "PONG" and fields == {"seq": 5, "tick": 1234}


@DC_ONLY
def test_parameters_reach_the_stage(node):
    for param, value in zip(protocol.SMC_PARAMS, (1.5, 0.01, 2.0, 30e-6)):
        assert ack_code(node, protocol.encode("SMC_PARAM", axis="Y", seq=1 + len(param), param=param, value=value)) == 0
    rec = node.stage.axis_records()[1]
    assert (rec["p1"], rec["mu"]) == (1.5, 2.0) and rec["d"] == pytest.approx(30e-6)
    assert ack_code(node, protocol.encode("CONTROLLER", axis="Y", seq=20, controller="pid")) == ErrorCode.OK
    assert node.stage.status("Y").controller.name == "PID"
    assert ack_code(node, protocol.encode("PROFILE", axis="Y", seq=21, accel=0.25, vmax=0.01)) == ErrorCode.OK
    rec = node.stage.axis_records()[1]
    assert (rec["accel"], rec["vmax"]) == pytest.approx((0.25, 0.01))


# ---- retries are idempotent per axis ------------------------------------------------
def decoded(frames):
    return [(protocol.decode(f)[0].name, protocol.decode(f)[1]) for f in frames]


def test_an_x_move_resent_after_a_y_move_is_reacked_and_not_done_again(node):
    x_move = protocol.encode("MOVE", axis="X", seq=3, target=2e-3)
    assert ack_code(node, x_move) == ErrorCode.OK
    x_done = run_until_done(node)
    assert ack_code(node, protocol.encode("MOVE", axis="Y", seq=4, target=1e-3)) == ErrorCode.OK
    run_until_done(node)
    replies = answers(node, x_move)  # a late retry of the X move
    assert [name for name, _ in replies] == ["ACK", "MOVE_DONE", "MOVE_DONE_TIME"]
    assert replies[0][1]["code"] == ErrorCode.OK and replies[1][1] == x_done[0][1]
    assert node.stage.status("X").state == AxisState.IDLE  # not started again


def test_an_old_move_resent_after_set_zero_or_a_newer_move_does_not_move_the_axis(node):
    old = protocol.encode("MOVE", axis="X", seq=10, target=3e-3)
    assert ack_code(node, old) == ErrorCode.OK
    old_done = run_until_done(node)
    assert ack_code(node, protocol.encode("SET_ZERO", axis="X", seq=11)) == ErrorCode.OK
    assert [name for name, _ in answers(node, old)] == ["ACK", "MOVE_DONE", "MOVE_DONE_TIME"]
    node.stage.run(3000)
    assert node.stage.status("X").state == AxisState.IDLE and abs(node.stage.encoder_counts("X")) <= 2
    newer = protocol.encode("MOVE", axis="X", seq=12, target=1e-3)
    assert ack_code(node, newer) == ErrorCode.OK
    newer_done = run_until_done(node)
    replies = answers(node, old)  # older than the newest MOVE of X: still a resend, not a new move
    assert replies[0][1]["code"] == ErrorCode.OK and replies[1][1] == old_done[0][1]
    node.stage.run(3000)
    assert abs(node.stage.encoder_counts("X") - newer_done[0][1]["position"]) <= 2
    assert node.event_frames(node.stage.run(20000, stop_on_event=True)) == []


def test_a_set_zero_of_x_resent_after_one_of_y_is_not_done_again(node):
    x_zero = protocol.encode("SET_ZERO", axis="X", seq=60)
    assert ack_code(node, x_zero) == ErrorCode.OK
    assert ack_code(node, protocol.encode("MOVE", axis="X", seq=61, target=1e-3)) == ErrorCode.OK
    run_until_done(node)
    assert ack_code(node, protocol.encode("SET_ZERO", axis="Y", seq=62)) == ErrorCode.OK
    here = node.stage.encoder_counts("X")
    assert ack_code(node, x_zero) == ErrorCode.OK  # a late retry: acked, and X keeps its zero
    assert node.stage.encoder_counts("X") == here and abs(here - 5000) <= 9


def test_a_stop_without_data_is_nacked_with_seq_and_axis_0(node):
    (name, fields), = answers(node, can.Message(arbitration_id=0x011, data=b"", is_extended_id=False))
    assert name == "ACK" and fields == {"command": 0x011, "seq": 0, "code": ErrorCode.BAD_LENGTH, "axis": 0}
    (name, fields), = answers(node, can.Message(arbitration_id=0x010, data=b"", is_extended_id=False))
    assert fields["axis"] == protocol.NO_AXIS  # ESTOP has no axis byte at all


# ---- every move reports its end -----------------------------------------------------
def start_long_move(node, seq, axis="X"):
    assert ack_code(node, protocol.encode("PROFILE", axis=axis, seq=seq - 1, accel=0.5, vmax=1e-3)) == ErrorCode.OK
    move = protocol.encode("MOVE", axis=axis, seq=seq, target=10e-3)
    assert ack_code(node, move) == ErrorCode.OK
    assert node.event_frames(node.stage.run(2000)) == []
    return move


def test_an_estop_ends_the_move_with_an_aborted_move_done_and_the_recovery_recipe_ends(node):
    move = start_long_move(node, seq=21)
    replies = answers(node, protocol.encode("ESTOP", seq=22))
    assert [name for name, _ in replies] == ["FAULT", "FAULT", "MOVE_DONE", "MOVE_DONE_TIME", "ACK"]
    done, timing = replies[2][1], replies[3][1]
    assert done["seq"] == 21 and done["axis"] == 0 and done["stopped"] == 1 and done["aborted"] == 1
    assert timing["seq_low"] == 21 and timing["settle_ticks"] == 2000
    # the recipe for a lost done: STATUS_REQUEST, then the same MOVE frame again
    status = [f for name, f in answers(node, protocol.encode("STATUS_REQUEST", axis="X", seq=23)) if name == "STATUS"]
    assert status[0]["state"] == AxisState.ESTOP
    assert answers(node, move)[1:] == [("MOVE_DONE", done), ("MOVE_DONE_TIME", timing)]
    assert ack_code(node, protocol.encode("CLEAR", axis="X", seq=24)) == ErrorCode.OK
    assert answers(node, move)[1:] == [("MOVE_DONE", done), ("MOVE_DONE_TIME", timing)]  # after CLEAR too
    assert node.stage.status("X").state == AxisState.IDLE


def test_a_single_parameter_write_keeps_the_gains_set_by_a_server_call():
    """The node holds no copy of the gains: one SMC_PARAM or PID_PARAM changes that one only."""
    from plant_sim.bench.in_process import InProcessStage

    with InProcessStage(channel="gains-kept") as sim:
        sim.call(lambda stage: stage.set_smc("X", 1.5, 0.01, 2.0, 30e-6))
        sim.call(lambda stage: stage.set_pid("X", 0.5, 0.002, 0.9))
        with can.Bus(interface="virtual", channel="gains-kept") as bus:
            for frame in (protocol.encode("SMC_PARAM", axis="X", seq=1, param="mu", value=3.0),
                          protocol.encode("PID_PARAM", axis="X", seq=2, param="kd", value=0.4)):
                bus.send(frame)
                while not ((reply := bus.recv(10.0)) and protocol.decode(reply)[0].name == "ACK"):
                    assert reply is not None, "no ACK"
                assert protocol.decode(reply)[1] == {"command": frame.arbitration_id, "seq": frame.data[1],
                                                     "code": 0, "axis": 0}
        smc, pid = sim.call(lambda stage: (stage.smc_gains("X"), stage.pid_gains("X")))
    assert smc == pytest.approx((1.5, 0.01, 3.0, 30e-6)) and pid == pytest.approx((0.5, 0.002, 0.4))


def test_a_clear_during_a_move_ends_it_aborted(node):
    start_long_move(node, seq=31, axis="Y")
    replies = answers(node, protocol.encode("CLEAR", axis="Y", seq=32))
    assert [name for name, _ in replies] == ["MOVE_DONE", "MOVE_DONE_TIME", "ACK"]
    assert replies[0][1]["seq"] == 31 and replies[0][1]["aborted"] == 1
    assert node.stage.status("Y").state == AxisState.IDLE


@DC_ONLY
def test_a_fault_ends_the_move_with_the_fault_then_an_aborted_move_done(node):
    # a PID without gain cannot follow: more than 2 mm behind the profile is a following error
    for seq, (param, value) in enumerate([("kp", 0.0), ("ki", 1e-9), ("kd", 0.0)], start=40):
        assert ack_code(node, protocol.encode("PID_PARAM", axis="X", seq=seq, param=param, value=value)) == 0
    assert ack_code(node, protocol.encode("CONTROLLER", axis="X", seq=43, controller="pid")) == 0
    move = protocol.encode("MOVE", axis="X", seq=44, target=20e-3)
    assert ack_code(node, move) == ErrorCode.OK
    events = run_until_done(node)
    assert [m.name for m, _ in events] == ["FAULT", "MOVE_DONE", "MOVE_DONE_TIME"]
    assert events[0][1]["faults"] == 4 and events[1][1]["seq"] == 44 and events[1][1]["aborted"] == 1
    assert answers(node, move)[1:] == [(m.name, f) for m, f in events[1:]]  # the recipe's resend gets it


# ---- periodic status counts its periods ---------------------------------------------
def test_status_cycle_numbers_the_period_so_a_skipped_one_shows(node):
    assert ack_code(node, protocol.encode("STATUS_RATE", seq=50, divider=10)) == ErrorCode.OK
    cycles = []
    for ticks in (10, 10, 30, 10):  # the third period's status was not sent: cycles 1, 2, 5, 6
        node.stage.run(ticks)
        (_, status), (_, clock), *_ = decoded(node.status_frames())
        assert status["cycle"] == clock["cycle"] and clock["tick"] == node.stage.tick
        cycles.append(status["cycle"])
    assert cycles == [1, 2, 5, 6]
    requested = [f for name, f in answers(node, protocol.encode("STATUS_REQUEST", axis="X", seq=51)) if name == "STATUS"]
    assert requested[0]["cycle"] == 6  # a requested status repeats the last period's number


def test_periodic_status_at_realtime_sends_every_period():
    import time

    from plant_sim.bench.in_process import InProcessStage

    with InProcessStage(channel="status-realtime", speed="realtime"):
        bus = can.Bus(interface="virtual", channel="status-realtime")
        try:
            bus.send(protocol.encode("STATUS_RATE", seq=1, divider=10))  # every 1.02 ms
            seen, deadline = [], time.monotonic() + 10.0
            while len(seen) < 300 and time.monotonic() < deadline:  # 0.3 s of stage time
                frame = bus.recv(0.1)
                if frame is not None and frame.arbitration_id == protocol.message("STATUS_CLOCK").frame_id:
                    fields = protocol.decode(frame)[1]
                    if fields["axis"] == 0:
                        seen.append((fields["cycle"], fields["tick"]))
        finally:
            bus.shutdown()
    assert len(seen) == 300
    ticks = [tick for _, tick in seen]
    assert all(b - a == 10 for a, b in itertools.pairwise(ticks))  # not one period missing
    assert all((b - a) % 256 == 1 for (a, _), (b, _) in itertools.pairwise(seen))


def test_the_driver_ends_its_wait_on_a_move_another_client_cleared():
    from drivers.errors import StageFault
    from rig.testing.virtual import virtual_stage

    with virtual_stage("cleared") as (_, client, _, bus):
        client.set_profile("X", 0.5, 1e-3)
        seq = client.move("X", 10e-3)  # 10 s of stage time
        bus.send(protocol.encode("CLEAR", axis="X", seq=seq ^ 0x8000))  # someone else's CLEAR (a seq not the client's)
        with pytest.raises(StageFault, match="aborted") as err:
            client.wait_done("X", 5.0)
        assert err.value.state == AxisState.IDLE


def test_an_estop_frame_sent_again_after_a_clear_stops_the_stage_again(node):
    estop = protocol.encode("ESTOP", seq=30)
    assert ack_code(node, estop) == ErrorCode.OK
    assert ack_code(node, protocol.encode("CLEAR", axis="X", seq=31)) == ErrorCode.OK
    assert node.stage.status("X").state == AxisState.IDLE
    replies = answers(node, estop)  # the same frame: an emergency stop is never a mere retry
    assert [name for name, _ in replies] == ["FAULT", "FAULT", "ACK"]
    assert node.stage.status("X").state == AxisState.ESTOP


def test_telemetry_rate_sets_the_overview_and_the_landing_rate(node):
    frame = protocol.encode("TELEMETRY_RATE", seq=3, divider=490, landing_divider=1)
    assert bytes(frame.data)[3:7] == bytes([0xEA, 0x01, 0x01, 0x00])  # u16 490, u16 1
    assert ack_code(node, frame) == ErrorCode.OK
    assert (node.stage.trace_decimation, node.stage.landing_decimation) == (490, 1)
    # a host that knows only the divider (landing bits 0) gets the overview alone
    assert ack_code(node, protocol.encode("TELEMETRY_RATE", seq=4, divider=98, landing_divider=0)) == ErrorCode.OK
    assert (node.stage.trace_decimation, node.stage.landing_decimation) == (98, 0)
