"""A plan's step in lockstep sends the grant to its moves' end in the same burst as its MOVEs
(drivers.StageClient.move_together's then_wait_s, rig.lockstep.LockstepClock.grant_ahead): one
round trip fewer, and the step lands where it would have without the burst, a MOVE lost on the
way included (the simulator holds the clock until the client has resent it), whatever another
node sends meanwhile; a forged second answer to the grant is caught while it waits to be taken."""

from __future__ import annotations

import contextlib

import can
from can.interfaces.virtual import VirtualBus

import threading
import time

import pytest

from drivers import ForeignNode, StageClient, protocol
from plant_sim.bench import sim_protocol
from plant_sim.bench.in_process import InProcessStage
from rig.lockstep import LockstepClock
from rig.testing.virtual import virtual_channel

STEPS = [{"X": 1e-3, "Y": -2e-3}, {"X": 0.5e-3, "Y": 3e-3}, {"X": -4e-3, "Y": 3.08e-3}]
MOVE = protocol.message("MOVE").frame_id


class LosesAMove(VirtualBus):
    """A link that loses the client's first MOVE of axis Y on the way to the stage."""

    def __init__(self, channel: str):
        super().__init__(channel=channel)
        self.lost = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == MOVE and not self.lost and protocol.decode(msg)[1]["axis"] == 1:
            self.lost += 1
            return
        super().send(msg, timeout)


class LosesAnAck(VirtualBus):
    """A link that loses the first ACK of a MOVE on its way back to the client (it resends the MOVE)."""

    def __init__(self, channel: str):
        super().__init__(channel=channel)
        self.lost = 0

    def _recv_internal(self, timeout):
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None and msg.arbitration_id == protocol.message("ACK").frame_id and not self.lost and \
                protocol.decode(msg)[1]["command"] == MOVE:
            self.lost += 1
            return None, filtered
        return msg, filtered


@contextlib.contextmanager
def lockstep_client(name: str, bus_class=VirtualBus):
    """A fresh simulated stage of seed 0 in lockstep, a client on `bus_class`, and a tap recording
    every frame on the channel: (client, bus, frames)."""
    channel = virtual_channel(name)
    with InProcessStage(channel=channel, seed=0):
        bus = bus_class(channel=channel)
        tap = can.Bus(interface="virtual", channel=channel)
        frames = can.BufferedReader()
        notifier = can.Notifier(tap, [frames], timeout=0.05)
        client = StageClient(bus, timeout=0.3)
        try:
            clock = LockstepClock(client)
            clock.start()
            client.before_blocking = clock.run_to_event
            yield client, bus, frames
        finally:
            client.close()
            notifier.stop()
            tap.shutdown()
            bus.shutdown()


def steps(client: StageClient, ahead: bool, before_first=None) -> list:
    """Each step's dones: (axis, tick, position, settle ticks, fine-tuning loops) (the seqs are the client's own)."""
    out = []
    for i, targets in enumerate(STEPS):
        if i == 0 and before_first is not None:
            before_first()
        client.move_together(targets, then_wait_s=30.0 if ahead else None)
        out += [(r.axis, r.tick, r.position_counts, r.settle_ticks, r.fine_tune_loops)
                for r in client.wait_together(list(targets)).values()]
    return out


def recorded(frames: can.BufferedReader) -> list[can.Message]:
    out = []
    while (msg := frames.get_message(0.1)) is not None:
        out.append(msg)
    return out


def test_the_grant_goes_with_the_moves_one_per_step_and_the_steps_land_as_without_it():
    with lockstep_client("one-by-one") as (client, _, frames):
        alone = steps(client, ahead=False)
        controls_alone = [m for m in recorded(frames) if m.arbitration_id == sim_protocol.CONTROL.frame_id]
    with lockstep_client("ahead") as (client, _, frames):
        ahead = steps(client, ahead=True)
        seen = recorded(frames)
    assert ahead == alone and len(ahead) == 2 * len(STEPS)  # every done: the same ticks, positions, settle times
    controls = [m for m in seen if m.arbitration_id == sim_protocol.CONTROL.frame_id]
    assert len(controls) == len(controls_alone) == 1 + len(STEPS)  # the reset, then one grant a step either way
    hosts = [m for m in seen if m.arbitration_id in protocol.COMMAND_RANGE or m in controls]
    for control in controls[1:]:
        assert sim_protocol.decode(control)["moves"] == 0b11  # sent with the step's MOVEs, of X and Y
        before = hosts[:hosts.index(control)]
        assert [m.arbitration_id for m in before[-2:]] == [MOVE, MOVE]  # right after them (not after their ACKs)
    assert all(sim_protocol.decode(m)["moves"] == 0 for m in controls_alone)


def test_a_move_lost_in_the_burst_holds_the_clock_until_it_is_resent():
    with lockstep_client("clean") as (client, _, _):
        clean = steps(client, ahead=True)
    with lockstep_client("lossy", LosesAMove) as (client, bus, frames):
        lossy = steps(client, ahead=True)
        answers = [sim_protocol.decode(m) for m in recorded(frames) if m.arbitration_id == sim_protocol.CLOCK.frame_id]
    assert bus.lost == 1
    assert lossy == clean  # the step landed where the clean one did
    assert [a["held"] for a in answers].count(1) == 1  # for the first step's grant only one of its MOVEs had come


@pytest.mark.parametrize("other", [
    can.Message(arbitration_id=0x043, is_remote_frame=True, is_extended_id=False, dlc=8),  # a remote frame
    protocol.encode("PING", seq=12345),  # a monitoring tool's query
])
def test_what_another_node_sends_before_the_burst_does_not_stand_in_for_a_lost_move(other):
    """Only the stage's taking a new MOVE of each axis the grant names lets the clock run, not a count of frames."""
    with lockstep_client("clean-2") as (client, _, _):
        clean = steps(client, ahead=True)
    with lockstep_client("lossy-2", LosesAMove) as (client, bus, frames):
        node = can.Bus(interface="virtual", channel=bus.channel_id)  # another node
        try:
            lossy = steps(client, ahead=True, before_first=lambda: (node.send(other), time.sleep(0.05)))
        finally:
            node.shutdown()
    assert bus.lost == 1 and lossy == clean


def test_a_second_different_answer_to_a_grant_sent_ahead_is_caught_before_it_is_taken():
    """The grant's answer waits to be taken while the client resends a MOVE whose ACK was lost: a
    different SIM_CLOCK for its seq meanwhile is another node's, as for any SIM_CONTROL."""
    with lockstep_client("forged-ahead", LosesAnAck) as (client, bus, frames):
        node = can.Bus(interface="virtual", channel=bus.channel_id)  # another node
        forged, stop = [], threading.Event()

        def forge():  # right after the simulator's answer to the step's grant, one of its own for that seq
            while not stop.is_set() and not forged:
                msg = node.recv(0.05)
                if msg is not None and msg.arbitration_id == sim_protocol.CLOCK.frame_id and \
                        (real := sim_protocol.decode(msg))["tick"] > 0:
                    time.sleep(0.02)
                    node.send(sim_protocol.encode(sim_protocol.CLOCK, seq=real["seq"], lockstep=1, event=1,
                                                  tick=real["tick"] + 7))
                    forged.append(real["seq"])

        forger = threading.Thread(target=forge, daemon=True)
        forger.start()
        try:
            with pytest.raises(ForeignNode, match="a second, different SIM_CLOCK"):
                client.move_together(STEPS[0], then_wait_s=30.0)
                client.wait_together(list(STEPS[0]))
                client.ping()
        finally:
            stop.set()
            forger.join(5)
            node.shutdown()
        assert bus.lost == 1 and forged
