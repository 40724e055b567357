"""StageClient's commands of several axes at once (move_together, wait_together,
status_together): every frame goes out before any answer is waited for, a lost one alone
is sent again, a refusal or a target beyond travel raises as for one axis."""

from __future__ import annotations

import threading
import time

import can
import pytest

from drivers import CommandRejected, StageClient, TargetOutOfRange, protocol
from drivers.protocol import ErrorCode
from rig.testing.virtual import virtual_channel, virtual_stage

MOVE = protocol.message("MOVE").frame_id


class ScriptedStage(can.Listener):
    """Answers PINGs, and MOVEs with an ACK (code per axis) but for the first MOVE of the axes in `lose`."""

    def __init__(self, bus: can.BusABC, lose=(), codes=None):
        self.bus, self.lose, self.codes = bus, set(lose), codes or {}
        self.moves: list[int] = []  # axis numbers, as the MOVE frames came
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == protocol.message("PING").frame_id:  # the client first learns the clock
            self.bus.send(protocol.encode("PONG", scaling=False, seq=protocol.decode(msg)[1]["seq"], tick=1000))
        if msg.arbitration_id != MOVE:
            return
        f = protocol.decode(msg)[1]
        with self._lock:
            self.moves.append(f["axis"])
            axis = protocol.AXES[f["axis"]]
            if axis in self.lose:
                self.lose.discard(axis)
                return
        self.bus.send(protocol.encode("ACK", scaling=False, command=MOVE, seq=f["seq"], code=self.codes.get(axis, 0),
                                      axis=f["axis"]))


@pytest.fixture
def scripted():
    channel = virtual_channel("together")
    stage_bus = can.Bus(interface="virtual", channel=channel)
    client = StageClient(can.Bus(interface="virtual", channel=channel), timeout=0.2, retries=2)
    notifier = None
    try:
        def start(**kwargs) -> ScriptedStage:
            nonlocal notifier
            stage = ScriptedStage(stage_bus, **kwargs)
            notifier = can.Notifier(stage_bus, [stage], timeout=0.05)
            return stage
        yield client, start
    finally:
        client.close()
        if notifier is not None:
            notifier.stop()
        stage_bus.shutdown()


def test_a_lost_move_is_sent_again_alone(scripted):
    client, start = scripted
    stage = start(lose={"Y"})
    seqs = client.move_together({"X": 1e-3, "Y": 2e-3})
    assert set(seqs) == {"X", "Y"} and seqs["X"] != seqs["Y"]
    assert stage.moves == [0, 1, 1]  # X once, Y again after its ACK did not come


def test_a_refused_move_raises_after_both_were_sent(scripted):
    client, start = scripted
    stage = start(codes={"Y": int(ErrorCode.BEYOND_TRAVEL)})
    with pytest.raises(CommandRejected) as err:
        client.move_together({"X": 1e-3, "Y": 2e-3})
    assert err.value.code == ErrorCode.BEYOND_TRAVEL and "MOVE Y" in str(err.value)
    assert stage.moves == [0, 1]


def test_a_target_beyond_travel_sends_nothing(scripted):
    client, start = scripted
    stage = start()
    with pytest.raises(TargetOutOfRange):
        client.move_together({"X": 1e-3, "Y": 1.0})
    with pytest.raises(ValueError, match="no axis 'Q'"):
        client.move_together({"X": 1e-3, "Q": 1e-3})
    assert stage.moves == []


def test_two_axes_moved_waited_for_and_asked_together_match_one_at_a_time():
    with virtual_stage("together-sim") as (sim, client, reader, _):
        client.move_together({"X": 2e-3, "Y": -1e-3})
        results = client.wait_together(["X", "Y"])
        assert abs(results["X"].position_m - 2e-3) < 2e-6 and abs(results["Y"].position_m + 1e-3) < 2e-6
        time.sleep(0.3)  # the creep after a done can still take a count (the firmware's still tolerates one): over
        statuses = client.status_together(["X", "Y"])
        for axis in ("X", "Y"):
            assert abs(statuses[axis].position_counts - results[axis].position_counts) <= 1
            assert client.status(axis).position_counts == statuses[axis].position_counts
