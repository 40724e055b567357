"""The simulated firmware's CAN interface, frame by frame (no bus, no threads)."""

from __future__ import annotations

import can
import pytest

from drivers import protocol
from drivers.protocol import ErrorCode
from plant_sim import AxisState, Stage
from plant_sim.can_node import StageNode


@pytest.fixture
def node():
    return StageNode(Stage(seed=0))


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
def test_bad_commands_are_nacked_counted_and_change_nothing(node, frame, code):
    before = node.stage.status("X")
    rec_before = node.stage._axes.copy()
    assert ack_code(node, frame) == code
    assert node.rejected == 1
    params = [n for n in rec_before.dtype.names if n in ("p1", "p2", "mu", "d", "kp", "ki", "kd", "accel", "vmax", "ctrl")]
    assert all((node.stage._axes[n] == rec_before[n]).all() for n in params)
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


def test_parameters_reach_the_stage(node):
    for param, value in zip(protocol.SMC_PARAMS, (1.5, 0.01, 2.0, 30e-6)):
        assert ack_code(node, protocol.encode("SMC_PARAM", axis="Y", seq=1 + len(param), param=param, value=value)) == 0
    rec = node.stage._axes[1]
    assert (rec["p1"], rec["mu"]) == (1.5, 2.0) and rec["d"] == pytest.approx(30e-6)
    assert ack_code(node, protocol.encode("CONTROLLER", axis="Y", seq=20, controller="pid")) == ErrorCode.OK
    assert node.stage.status("Y").controller.name == "PID"
    assert ack_code(node, protocol.encode("PROFILE", axis="Y", seq=21, accel=0.25, vmax=0.01)) == ErrorCode.OK
    assert (rec["accel"], rec["vmax"]) == pytest.approx((0.25, 0.01))
