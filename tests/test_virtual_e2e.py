"""Drivers and simulated stage end to end over python-can's virtual bus (one process)."""

from __future__ import annotations

import itertools
import time

import can
import pytest

from drivers import (
    AxisState,
    CommandRejected,
    ErrorCode,
    StageClient,
    StageFault,
    StageTimeout,
    TargetOutOfRange,
    protocol,
)
from plant_sim.bench.in_process import InProcessStage
from plant_sim.model import Stage
from rig.testing.virtual import virtual_stage


@pytest.fixture
def rig():
    """(simulated stage, client, a tap that records every frame on the bus, the tap's bus)."""
    with virtual_stage("e2e") as parts:
        yield parts


_marker_seqs = itertools.count(0xF000)


def frames(tap_bus, tap, name=None) -> list[dict]:
    """The frames (of message `name`) the tap has seen since the last call, up to the stage's
    answer to a PING the tap sends now: the stage answers in order, so all it sent before is in."""
    seq = next(_marker_seqs) & 0xFFFF
    tap_bus.send(protocol.encode("PING", seq=seq))
    out = []
    while True:
        msg = tap.get_message(10.0)
        assert msg is not None, f"no PONG to the tap's PING seq {seq}"
        fields = protocol.decode(msg)[1]
        if msg.arbitration_id == protocol.message("PONG").frame_id and fields["seq"] == seq:
            return out
        if name is None or msg.arbitration_id == protocol.message(name).frame_id:
            out.append(fields)


def test_move_both_axes_and_wait_done_same_as_the_bare_stage(rig):
    _, client, _, _ = rig
    assert client.ping() >= 0
    seq_x = client.move("X", 5e-3)
    seq_y = client.move("Y", -3e-3)
    x, y = client.wait_done("X"), client.wait_done("Y")
    assert (x.axis, x.seq, y.axis, y.seq) == ("X", seq_x, "Y", seq_y)
    bare = Stage(seed=0)
    bare.move("X", 25000 * 0.2e-6)
    bx = bare.run_until_done("X")
    bare = Stage(seed=0)
    bare.move("Y", -15000 * 0.2e-6)
    by = bare.run_until_done("Y")
    for got, want in ((x, bx), (y, by)):
        assert (got.position_counts, got.settle_ticks, got.fine_tune_loops, got.stopped) == \
               (want.position_counts, want.settle_ticks, want.fine_tune_loops, want.stopped)
        assert got.position_m == pytest.approx(want.position_counts * 0.2e-6)
        assert got.settle_time_s == pytest.approx(want.settle_ticks * protocol.TICK_S)
    assert abs(x.position_m - 5e-3) < 2e-6 and abs(y.position_m + 3e-3) < 2e-6
    assert x.tick < client.ping()
    status = client.status("X")
    assert status.state == AxisState.IDLE and status.position_counts == x.position_counts


def test_a_target_beyond_travel_is_refused_before_sending_and_nacked_when_sent_raw(rig):
    sim, client, tap, tap_bus = rig
    with pytest.raises(TargetOutOfRange):
        client.move("X", 40e-3)
    with pytest.raises(TargetOutOfRange):
        client.move("X", float("nan"))
    assert frames(tap_bus, tap, "MOVE") == []  # nothing went out
    tap_bus.send(protocol.encode("MOVE", axis="X", seq=77, target=40e-3))
    (ack,) = frames(tap_bus, tap, "ACK")
    assert (ack["command"], ack["seq"], ack["code"]) == (0x020, 77, ErrorCode.BEYOND_TRAVEL)
    client.travel_limits_m = (-1.0, 1.0)  # the limit is the client's to set
    with pytest.raises(CommandRejected) as err:
        client.move("X", 40e-3)
    assert err.value.code == ErrorCode.BEYOND_TRAVEL
    assert client.status("X").state == AxisState.IDLE


def test_a_malformed_frame_is_nacked_and_counted(rig):
    _, client, tap, tap_bus = rig
    assert client.status("Y").rejected_frames == 0
    frames(tap_bus, tap)
    tap_bus.send(can.Message(arbitration_id=0x020, data=b"\x01\x05\x00\x10", is_extended_id=False))
    tap_bus.send(can.Message(arbitration_id=0x031, data=bytes([1, 6, 0, 99, 0, 0, 0, 0]), is_extended_id=False))
    acks = frames(tap_bus, tap, "ACK")
    assert [(a["command"], a["seq"], a["code"]) for a in acks] == [
        (0x020, 5, ErrorCode.BAD_LENGTH), (0x031, 6, ErrorCode.BAD_PARAMETER)]
    status = client.status("Y")
    assert status.rejected_frames == 2 and status.state == AxisState.IDLE and status.position_counts == 0


def test_a_duplicate_seq_is_not_executed_again(rig):
    sim, client, tap, tap_bus = rig
    done = client.move_and_wait("X", 1e-3)
    frame = protocol.encode("MOVE", axis="X", seq=done.seq, target=1e-3)  # what a retry would send
    client.move_and_wait("Y", 1e-3)
    frames(tap_bus, tap)
    tap_bus.send(frame)
    seen = frames(tap_bus, tap)
    assert [f.get("code") for f in seen if "code" in f] == [ErrorCode.OK]
    assert [f["seq"] for f in seen if "fine_tune_loops" in f] == [done.seq]  # the done replayed
    assert client.status("X").state == AxisState.IDLE
    assert frames(tap_bus, tap, "MOVE_DONE") == []
    assert abs(client.status("X").position_counts - done.position_counts) <= 1  # it held there (a count of dither)


def test_stop_estop_clear_zero_and_open_loop(rig):
    _, client, _, _ = rig
    client.set_profile("X", 0.5, 1e-3)  # 20 s of stage time: the stop comes well before the end
    client.move("X", 20e-3)
    client.stop("X")
    stopped = client.wait_done("X")
    assert stopped.stopped and stopped.position_m < 15e-3
    client.set_profile("Y", 0.5, 1e-3)
    client.move("Y", 10e-3)
    client.estop()
    with pytest.raises(StageFault) as err:
        client.wait_done("Y")
    assert err.value.axis == "Y" and err.value.state == AxisState.ESTOP
    with pytest.raises(CommandRejected) as err:
        client.move("Y", 0.0)
    assert err.value.code == ErrorCode.FAULTED
    client.clear("Y")
    client.clear("X")
    client.set_zero("X")
    assert client.status("X").position_counts == 0
    client.open_loop("X", 0.0, 1)
    assert client.status("X").state == AxisState.OPEN_LOOP
    client.clear("X")
    with pytest.raises(ValueError):
        client.set_controller("X", "lqr")
    client.set_controller("X", "pid")
    client.set_pid_params("X", 0.28, 0.001, 0.7)
    client.set_smc_params("X", 1.0, 0.0077, 1.068, 20e-6)
    with pytest.raises(CommandRejected):
        client.set_smc_params("X", 1.0, 0.0077, -1.0, 20e-6)
    client.set_status_rate(980)
    client.set_telemetry_rate(0)
    assert client.move_and_wait("X", -1e-3).position_m == pytest.approx(-1e-3, abs=20e-6)


def test_retries_carry_moves_through_a_lossy_bus():
    with InProcessStage(channel="lossy", seed=1, drop_rate=0.15) as sim:
        with StageClient(can.Bus(interface="virtual", channel="lossy"), timeout=0.1, retries=8) as client:
            for target in (2e-3, -1e-3, 3e-3, 0.0, 1e-3, -2e-3):
                done = client.move_and_wait("X", target, timeout_s=20)
                assert abs(done.position_m - target) < 3e-6
            client.bus.shutdown()
        assert sim.transport.dropped > 0


def test_a_lost_command_is_sent_again_after_resend_s_not_after_a_whole_timeout():
    with InProcessStage(channel="lose-one", seed=1):
        with StageClient(can.Bus(interface="virtual", channel="lose-one"), timeout=5.0, retries=1, resend_s=0.05) as client:
            real_send, lost = client.bus.send, []

            def lose_the_first_move(msg, timeout=None):
                if msg.arbitration_id == protocol.message("MOVE").frame_id and not lost:
                    lost.append(msg)  # as if the bus lost it
                    return
                real_send(msg, timeout)

            client.bus.send = lose_the_first_move
            started = time.monotonic()
            client.move("X", 1e-3)  # acked: sent again well before the 5 s timeout
            assert lost and time.monotonic() - started < 2.5
            assert abs(client.wait_done("X", timeout_s=20).position_m - 1e-3) < 3e-6
            client.bus.shutdown()


def test_resend_waits_double_up_to_the_timeout():
    from drivers.client import resend_waits

    assert list(itertools.islice(resend_waits(0.1, 1.0), 7)) == [0.1, 0.2, 0.4, 0.8, 1.0, 1.0, 1.0]
    assert list(itertools.islice(resend_waits(2.0, 1.0), 2)) == [1.0, 1.0]  # never longer than the timeout


def test_no_stage_is_a_timeout_that_says_what_it_waited_for():
    bus = can.Bus(interface="virtual", channel="nobody-home")
    with StageClient(bus, timeout=0.05, retries=1) as client:
        with pytest.raises(StageTimeout, match="PING"):
            client.ping()
        with pytest.raises(StageTimeout, match="no answer from the stage"):
            client.move("X", 1e-3)
    bus.shutdown()


def test_open_honours_python_cans_own_configuration(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-the-environment")
    with InProcessStage(channel="from-the-environment", seed=0):
        with StageClient.open() as client:
            assert client.bus.channel_info.startswith("Virtual")
            assert client.ping() >= 0


def test_realtime_speed_paces_the_stage_clock_to_wall_time():
    with InProcessStage(channel="realtime", seed=0, speed="realtime"):
        with StageClient(can.Bus(interface="virtual", channel="realtime")) as client:
            first, start = client.ping(), time.monotonic()
            time.sleep(0.3)
            ticks = client.ping() - first
            elapsed = time.monotonic() - start
            assert ticks == pytest.approx(elapsed / protocol.TICK_S, rel=0.15)
            client.bus.shutdown()


def test_a_client_joins_the_notifier_the_bus_has_and_leaves_it_running():
    with InProcessStage(channel="given-notifier", seed=0):
        bus = can.Bus(interface="virtual", channel="given-notifier")
        heard = can.BufferedReader()
        notifier = can.Notifier(bus, [heard], timeout=0.05)  # python-can: one Notifier per bus
        try:
            with pytest.raises(ValueError):
                can.Notifier(bus, [])  # why the client cannot make its own
            with StageClient(bus, notifier=notifier) as client:
                assert client.ping() >= 0
                assert client.move_and_wait("X", 1e-3).position_m == pytest.approx(1e-3, abs=2e-6)
            assert not notifier.stopped and notifier.listeners == [heard]  # the client's listener is off it again
            with StageClient(bus, notifier=notifier) as again:  # and a second client on it later works too
                assert again.ping() >= 0
            assert heard.get_message(0) is not None  # the other listener heard it all along
        finally:
            notifier.stop()
            bus.shutdown()


def test_a_client_without_a_notifier_makes_its_own_and_stops_it_on_close():
    with InProcessStage(channel="own-notifier", seed=0):
        bus = can.Bus(interface="virtual", channel="own-notifier")
        try:
            with StageClient(bus) as client:
                assert client.ping() >= 0
                (own,) = can.Notifier.find_instances(bus)
            assert own.stopped and can.Notifier.find_instances(bus) == ()
        finally:
            bus.shutdown()


def test_a_notifier_of_another_bus_is_refused():
    with can.Bus(interface="virtual", channel="one") as bus, can.Bus(interface="virtual", channel="other") as other:
        with can.Notifier(other, [], timeout=0.05) as notifier, pytest.raises(ValueError, match="does not serve"):
            StageClient(bus, notifier=notifier)
