"""Property: whatever valid, lost, forged and garbage frames reach the FrameRouter, in any
interleaving, it never holds a MoveResult or status the stage did not send: it holds the
true ones, or it raises. And lost frames alone never make it raise.

One stage's session, as the client drives it: PING (PONG), MOVE (ACK), periodic status,
the move's done, then the MOVE sent again (ACK and the done replayed: how the client
recovers a lost done). Frames may be lost anywhere but in the first exchange and the
final replay; forged frames come after the first PONG (the client pings before all else)."""

from __future__ import annotations

from itertools import pairwise

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import MoveResult, StageError, protocol
from drivers.router import FrameRouter

MOVE_SEQ, PING_SEQ = 4660, 17
AXIS = 0


def frame(name: str, **fields) -> can.Message:
    return protocol.encode(name, scaling=False, **fields)


def done_pair(seq: int, position: int, settle: int, tick: int) -> list[can.Message]:
    return [frame("MOVE_DONE", axis=AXIS, seq=seq, fine_tune_loops=1, stopped=0, position=position),
            frame("MOVE_DONE_TIME", seq_low=seq & 0xFF, settle_ticks=settle, tick=tick & protocol.CLOCK_MASK)]


def status_pair(cycle: int, position: int, tick: int) -> list[can.Message]:
    return [frame("STATUS", axis=AXIS, state=0, faults=0, cycle=cycle, position=position),
            frame("STATUS_CLOCK", axis=AXIS, cycle=cycle, rejected=0, tick=tick & protocol.CLOCK_MASK)]


@st.composite
def sessions(draw):
    t0 = draw(st.integers(10 ** 6, 2 ** 40))
    position = draw(st.integers(-100_000, 100_000))
    settle = draw(st.integers(100, 50_000))
    n_status = draw(st.integers(0, 4))
    ping = frame("PING", seq=PING_SEQ)
    move = frame("MOVE", axis=AXIS, seq=MOVE_SEQ, target=position)
    # (kind, frame, may be lost): "sent" frames are the client's, the rest the stage's
    head = [("sent", ping, False), ("stage", frame("PONG", seq=PING_SEQ, tick=t0), False), ("sent", move, False),
            ("stage", frame("ACK", command=move.arbitration_id, seq=MOVE_SEQ, code=0, axis=AXIS), True)]
    body, tick, statuses = [], t0 + 10, []
    for cycle in range(n_status):
        tick += 1000
        statuses.append((cycle, position - 50 + cycle, tick))
        body.append([("stage", m, True) for m in status_pair(cycle, position - 50 + cycle, tick)])
    done_tick = t0 + 5 + settle
    truth = MoveResult(axis="X", seq=MOVE_SEQ, position_counts=position, position_m=position * protocol.COUNT_M,
                       settle_ticks=settle, settle_time_s=settle * protocol.TICK_S, fine_tune_loops=1, stopped=False,
                       tick=done_tick)
    original = [("stage", m, True) for m in done_pair(MOVE_SEQ, position, settle, done_tick)]
    # the done comes among the statuses as its tick says
    at = sum(1 for _, _, t in statuses if t < done_tick)
    body.insert(at, original)
    tail = [("sent", move, False),
            ("stage", frame("ACK", command=move.arbitration_id, seq=MOVE_SEQ, code=0, axis=AXIS), False)]
    tail += [("stage", m, False) for m in done_pair(MOVE_SEQ, position, settle, done_tick)]
    lost = draw(st.lists(st.booleans(), min_size=sum(len(b) for b in body) + 1, max_size=sum(len(b) for b in body) + 1))
    stream = head[:3] + [head[3] if not lost[-1] else ("lost", head[3][1], True)]
    i = 0
    for group in body:
        for kind, m, _ in group:
            stream.append((kind, m, True) if not lost[i] else ("lost", m, True))
            i += 1
    stream += tail
    return stream, truth, statuses, t0, position


FORGERIES = {
    "second_ack": lambda t0, pos: [frame("ACK", command=protocol.message("MOVE").frame_id, seq=MOVE_SEQ, code=0, axis=0)],
    "stray_ack": lambda t0, pos: [frame("ACK", command=protocol.message("CLEAR").frame_id, seq=999, code=0, axis=0)],
    "stray_pong": lambda t0, pos: [frame("PONG", seq=PING_SEQ + 1, tick=2 ** 47)],
    "other_done": lambda t0, pos: done_pair(MOVE_SEQ, pos + 25455, 100, t0 + 200),
    "stale_status": lambda t0, pos: status_pair(200, pos + 25455, t0 - 10 ** 6),  # from before the first PONG
}
ALWAYS_CAUGHT = {"stray_ack", "stray_pong", "other_done", "stale_status"}  # "second_ack": not if the first was lost
GARBAGE = [
    can.Message(arbitration_id=0x300, data=b"\x01\x02", is_extended_id=False),  # another node's: ignored
    can.Message(arbitration_id=protocol.message("ACK").frame_id, data=bytes(8), is_extended_id=True),  # extended
    can.Message(arbitration_id=protocol.message("MOVE_DONE").frame_id, is_remote_frame=True, dlc=8),  # remote
    can.Message(arbitration_id=protocol.message("STATUS").frame_id, data=b"\x00\x01", is_extended_id=False),  # short
]


@settings(max_examples=150, deadline=None)
@given(sessions(), st.lists(st.tuples(st.sampled_from(sorted(FORGERIES)), st.integers(0, 100)), max_size=3),
       st.lists(st.tuples(st.integers(0, len(GARBAGE) - 1), st.integers(0, 100)), max_size=3))
def test_the_router_holds_the_true_results_or_raises(session, forgeries, garbage):
    stream, truth, statuses, t0, position = session
    inserts = []
    for name, where in forgeries:
        inserts.append((where, [("forged", m, name) for m in FORGERIES[name](t0, position)]))
    for index, where in garbage:
        inserts.append((where, [("garbage", GARBAGE[index], index)]))
    frames = list(stream)
    for where, group in sorted(inserts, key=lambda x: -x[0]):  # after the first PONG, anywhere (whole)
        at = 2 + where * (len(stream) - 2) // 100
        frames[at:at] = group

    now = [0.0]
    router = FrameRouter(wall_clock=lambda: now[0])
    errors = []
    for kind, msg, _ in frames:
        now[0] += 1e-3
        if kind == "sent":
            router.sent(msg)
        elif kind != "lost":
            router.on_message_received(msg)
    now[0] += 1.0  # every early answer has had its grace
    try:
        router.check()
    except StageError as err:
        errors.append(err)

    delivered = [k for k, _, _ in frames]
    intact = []  # the statuses whose two halves arrived back to back
    received = [(k, m, x) for k, m, x in frames  # what the router takes for the stage's
                if k not in ("sent", "lost") and not (k == "garbage" and x != 3)]
    for (k1, m1, _), (k2, m2, _) in pairwise(received):
        if k1 == k2 == "stage" and m1.arbitration_id == protocol.message("STATUS").frame_id \
                and m2.arbitration_id == protocol.message("STATUS_CLOCK").frame_id \
                and protocol.decode(m1)[1]["cycle"] == protocol.decode(m2)[1]["cycle"]:
            intact.append(protocol.decode(m2)[1]["cycle"])
    forged = {x for k, _, x in frames if k == "forged"}
    short_garbage = any(k == "garbage" and x == 3 for k, _, x in frames)

    if not forged and not short_garbage:
        assert not errors, errors  # lost frames and ignorable garbage are no forgery
    if forged & ALWAYS_CAUGHT:
        assert errors
    if short_garbage:
        assert errors or forged
    if not forged and not short_garbage:
        assert router.done.get("X") == truth  # the final replay always comes
    if not errors:
        assert router.done.get("X") in (None, truth)  # a forged frame may break the true pair, never replace it
        held = router.status.get("X")
        if intact:
            _, pos, tick = statuses[intact[-1]]
            assert (held.position_counts, held.tick) == (pos, tick)
        else:
            assert held is None
    assert "forged" not in delivered or errors or forged <= {"second_ack"}
