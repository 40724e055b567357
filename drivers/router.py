"""Sorts the stage's frames for the client's blocking calls. It runs on the
can.Notifier's thread: it only decodes, checks, stores and wakes the waiting calls.

Classic CAN has no authentication, so the router checks what one stage could have sent
and stops everything (ForeignNode) at the first frame it could not have:
- every command on the bus (the client's own, other hosts') is owed exactly one answer
  (ACK/NACK, or PONG for a PING): a second answer, or one to a command nobody sent;
- a MOVE_DONE of a move nobody commanded, one that starts before its MOVE was sent, or
  two different ones for one move (a replay of the same one is how lost dones come back);
- a stage clock that runs backwards, or jumps further than wall time can explain.
Lost frames are not forgeries: a retry is a command sent again (owed another answer), an
unpaired half of a two-frame message is dropped, and a replayed done must equal the first.
An answer may come just before the command it answers (python-can's virtual bus hands a
frame to its receivers one after the other, so the stage can answer another host's frame
before it reaches us): it is given ANSWER_GRACE_S to meet its command.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable

import can

from . import protocol
from .errors import ForeignNode, ProtocolError, StageError
from .protocol import AXES, CLOCK_MASK, COMMAND_RANGE, COUNT_M, TICK_S, AxisState, Fault
from .results import AxisStatus, MoveResult

# The stage clock runs at real time on a real stage and at most ~1000x in the simulator's
# `--speed max` idle time. A clock may run this much faster than wall time between two
# frames, plus a slack of CLOCK_SLACK_TICKS (7.6 h of stage time) for frames that queued
# up on their way; a bigger jump (a PONG at 2**47, say) is no stage's.
MAX_CLOCK_RATE = 20_000
CLOCK_SLACK_TICKS = 1 << 28
ANSWER_GRACE_S = 0.25
_COMMANDS_KEPT = 1 << 16  # commands whose answers are still tracked
_HARMLESS = protocol.QUERIES | {"ESTOP", "STATUS_RATE"}  # other hosts' commands that change no measurement
_MOVES_KEPT = 1024  # moves (axis, seq) whose done is checked
_SETTLE_MAX = (1 << 24) - 1  # settle_ticks saturates
MOVE_HISTORY = 16  # the firmware re-acks (and replays the done of) any of the last 16 MOVEs of an axis
_MOVE = protocol.message("MOVE").frame_id
_PING = protocol.message("PING").frame_id


def _command_name(frame_id: int) -> str:
    known = protocol.COMMANDS.get(frame_id)
    return known.name if known is not None else f"command 0x{frame_id:03X}"


def _bounded_set(store: OrderedDict, key, value, kept: int) -> None:
    store[key] = value
    store.move_to_end(key)
    while len(store) > kept:
        store.popitem(last=False)


def notifier_failed(exc: Exception) -> StageError:
    """What a listener's on_error is told, when the Notifier's thread ended, as the StageError a
    waiting call raises (its cause kept: a full disk is told apart by it): the bus failed, or
    another of its listeners did (a trace writer on a full disk raises OSError, the bus itself
    can.CanError)."""
    what = "receiving from the CAN bus" if isinstance(exc, can.CanError) or not isinstance(exc, OSError) \
        else "a listener on the CAN bus (such as a trace file)"
    error = StageError(f"{what} failed: {exc}")
    error.__cause__ = exc
    return error


class FrameRouter(can.Listener):
    def __init__(self, wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.changed = threading.Condition()
        self.arrivals = 0  # frames routed so far (commands seen or sent too): orders events
        self.done: dict[str, MoveResult] = {}  # latest per axis
        self.done_arrival: dict[str, int] = {}  # axis -> arrival of its latest done
        self.moved: dict[str, int] = {}  # axis -> arrival of the last MOVE frame for it on the bus
        self.other_host: dict[str, tuple[int, str]] = {}  # axis -> (arrival, what) of another host's last command
        self.faults: dict[str, tuple[int, Fault, AxisState, int]] = {}  # axis -> (arrival, bits, state, tick)
        self.status: dict[str, AxisStatus] = {}  # latest per axis
        self.status_count = dict.fromkeys(AXES, 0)
        self.pushed: dict[str, int] = {}  # axis -> counts where a hand left it
        self.clock = 0  # the stage clock, extended to 64 bits from the 32 most frames carry
        self.clock_known = False  # once a PONG has given the full clock
        self.clock_heard = float("-inf")  # wall_clock() when a clock value last came
        self.error: StageError | None = None  # raised by the next waiting call
        self.foreign: str | None = None  # what gave another node away: raised by every call from then on
        self._wall = wall_clock
        self._replies: dict[tuple, object] = {}  # what the client waits for: key -> value once it came
        self._owed: OrderedDict[tuple[int, int], int] = OrderedDict()  # (command ID, seq) -> answers due
        self._overdrawn: dict[tuple[int, int], tuple[float, str]] = {}  # answered more than sent: since, what
        self._commanded: OrderedDict[tuple[str, int], tuple[bytes, int | None]] = OrderedDict()  # data, clock then
        self._dones: OrderedDict[tuple[str, int], MoveResult] = OrderedDict()  # the done heard for each move
        self._done_halves: OrderedDict[tuple[str, int], dict] = OrderedDict()  # and its first half
        self._move_history: dict[str, deque] = {}  # axis -> its last MOVE frames: one sent again is a retry
        self._half: tuple[str, dict] | None = None  # the last stage frame, if the first half of a pair
        self._handlers = {protocol.message(name).frame_id: handler for name, handler in (
            ("ACK", self._ack), ("PONG", self._pong), ("MOVE_DONE", self._move_done),
            ("MOVE_DONE_TIME", self._move_done_time), ("STATUS", self._status),
            ("STATUS_CLOCK", self._status_clock), ("FAULT", self._fault), ("PUSHED", self._pushed))}

    # ---- the Notifier's side ----------------------------------------------------
    def on_message_received(self, msg: can.Message) -> None:
        # (not is_rx: SocketCAN marks every frame made on this host so, a vcan0 stage's answers too;
        # the client's own sends never reach the router, they go to its loggers only)
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return  # not the stage's protocol
        if msg.arbitration_id in COMMAND_RANGE:
            self._note_other_host(msg)
            self.sent(msg)  # another host's command: the stage will answer it too
            return
        handler = self._handlers.get(msg.arbitration_id)
        if handler is None:
            return  # other nodes
        with self.changed:
            self._expire()
            self.arrivals += 1
            previous, self._half = self._half, None
            try:
                handler(protocol.decode(msg)[1], previous)
            except Exception as err:  # a frame the stage should never have sent
                self.error = ProtocolError(f"malformed frame from the stage: {msg} ({err})")
            if self._half is None or self.error is not None:  # (a first half alone changes nothing waited for)
                self.changed.notify_all()

    def break_pairs(self) -> None:
        """A frame of another protocol came from the stage's side (a simulator's SIM_CLOCK, rig.lockstep):
        the stage sends a pair's halves back to back, so no pair spans it (a second half after it
        is a lone half, not the end of the one before)."""
        with self.changed:
            self._half = None

    def on_error(self, exc: Exception) -> None:
        with self.changed:
            self.error = notifier_failed(exc)
            self.changed.notify_all()

    def _note_other_host(self, msg: can.Message) -> None:
        """Remember another host's command that may change the stage (not a query, not ESTOP, which
        the stage reports as a fault). A resend of a MOVE too: the stage does one it had refused."""
        message = protocol.COMMANDS.get(msg.arbitration_id)
        data = bytes(msg.data)
        if message is None or message.name in _HARMLESS or len(data) != 8:
            return  # a query, or a frame the stage refuses anyway
        axes = AXES if "axis" not in {sig.name for sig in message.signals} or data[0] >= len(AXES) else (AXES[data[0]],)
        with self.changed:
            for axis in axes:
                self.other_host[axis] = (self.arrivals + 1, f"{message.name} (seq {int.from_bytes(data[1:3], 'little')})")

    def sent(self, msg: can.Message) -> None:
        """A command went on the bus (call it before sending): the stage owes it an answer."""
        data = bytes(msg.data)
        seq = int.from_bytes(data[1:3], "little") if len(data) >= 3 else 0  # what a NACK carries back
        with self.changed:
            self.arrivals += 1
            key = (msg.arbitration_id, seq)
            owed = self._owed.get(key, 0) + 1
            _bounded_set(self._owed, key, owed, _COMMANDS_KEPT)
            if owed >= 0:
                self._overdrawn.pop(key, None)  # its answer came first
            if msg.arbitration_id == _MOVE and len(data) == 8 and data[0] < len(AXES):
                move = (AXES[data[0]], seq)
                if self._commanded.get(move, (None,))[0] != data:  # a new move (not a retry)
                    sent_at = self.clock if self.clock_known else None
                    _bounded_set(self._commanded, move, (data, sent_at), _MOVES_KEPT)
                history = self._move_history.setdefault(move[0], deque(maxlen=MOVE_HISTORY))
                if data not in history:  # not a retry of a recent MOVE of the axis: the stage does it anew
                    self._dones.pop(move, None)
                    self._done_halves.pop(move, None)
                history.append(data)
                self.moved[move[0]] = self.arrivals

    def distrust(self, seen: str) -> ForeignNode:
        """Another node gave itself away: every waiting call raises from now on."""
        with self.changed:
            if self.foreign is None:
                self.foreign = seen
            self.changed.notify_all()
            return ForeignNode(self.foreign)

    def _axis(self, number: int) -> str:
        if number >= len(AXES):
            raise ValueError(f"no axis {number}")
        return AXES[number]

    def _clock_ok(self, full: int, what: str) -> bool:
        """Whether a stage clock reading can follow the last one; notes it if so."""
        now = self._wall()
        if self.clock_known:
            if full < self.clock:
                self.distrust(f"{what} at stage tick {full} after tick {self.clock}: the stage clock ran backwards"
                              " (or the stage restarted)")
                return False
            elapsed = max(0.0, now - self.clock_heard)
            if full - self.clock > CLOCK_SLACK_TICKS + elapsed * MAX_CLOCK_RATE / TICK_S:
                self.distrust(f"{what} at stage tick {full}, {full - self.clock} ticks after tick {self.clock} "
                              f"heard {elapsed:.3f} s before: no stage clock runs that fast")
                return False
        self.clock, self.clock_heard = max(self.clock, full), now
        return True

    def _extend(self, low: int) -> int:
        """The full stage clock for its low 32 bits: the value nearest to the last one heard."""
        delta = (low - self.clock) & CLOCK_MASK
        return self.clock + (delta - (1 << 32) if delta >= 1 << 31 else delta)

    def _answer(self, key: tuple[int, int], what: str) -> bool:
        """Whether an answer was owed; if not, it has ANSWER_GRACE_S to meet its command."""
        owed = self._owed.get(key)
        _bounded_set(self._owed, key, (owed or 0) - 1, _COMMANDS_KEPT)
        if owed is not None and owed > 0:
            return True
        seen = (f"a second {what} to {_command_name(key[0])} seq {key[1]}" if owed is not None
                else f"{what} to {_command_name(key[0])} seq {key[1]}, which nobody sent")
        self._overdrawn.setdefault(key, (self._wall(), seen))
        return False

    def _expire(self) -> None:
        now = self._wall()
        for since, seen in list(self._overdrawn.values()):
            if now - since > ANSWER_GRACE_S:
                self.distrust(seen)
                self._overdrawn.clear()
                return

    def _ack(self, f: dict, _) -> None:
        if not self._answer((f["command"], f["seq"]), "ACK"):
            return
        key = ("ACK", f["command"], f["seq"])
        if key in self._replies:
            self._replies[key] = f["code"]

    def _pong(self, f: dict, _) -> None:
        if not self._answer((_PING, f["seq"]), "PONG (two stages on one bus?)"):
            return
        if not self._clock_ok(f["tick"], "a PONG"):
            return
        self.clock_known = True
        key = ("PONG", f["seq"])
        if key in self._replies:
            self._replies[key] = f["tick"]

    def _move_done(self, f: dict, _) -> None:
        move = (self._axis(f["axis"]), f["seq"])
        heard = self._done_halves.get(move)
        if heard is not None and heard != f:  # a replay is the same frame
            self.distrust(f"two different MOVE_DONEs of axis {move[0]} seq {move[1]}: {heard} and {f}")
            return
        _bounded_set(self._done_halves, move, f, _MOVES_KEPT)
        self._half = ("MOVE_DONE", f)

    def _move_done_time(self, f: dict, previous) -> None:
        if previous is None or previous[0] != "MOVE_DONE" or previous[1]["seq"] & 0xFF != f["seq_low"]:
            return  # not right after its MOVE_DONE (a half was lost): wait_done asks again
        first = previous[1]
        axis = self._axis(first["axis"])
        result = MoveResult(
            axis=axis, seq=first["seq"], position_counts=first["position"], position_m=first["position"] * COUNT_M,
            settle_ticks=f["settle_ticks"], settle_time_s=f["settle_ticks"] * TICK_S,
            fine_tune_loops=first["fine_tune_loops"], stopped=bool(first["stopped"]), tick=self._extend(f["tick"]),
            aborted=bool(first["aborted"]))
        move = (axis, result.seq)
        heard = self._dones.get(move)
        if heard is not None:
            if heard != result:
                self.distrust(f"two different MOVE_DONEs of axis {axis} seq {result.seq}: {heard} and {result}")
            return  # the same done replayed (a MOVE sent again): nothing new
        commanded = self._commanded.get(move)
        if commanded is None:
            self.distrust(f"a MOVE_DONE of axis {axis} seq {result.seq}, a move nobody commanded")
            return
        sent_at = commanded[1]
        started = result.tick - result.settle_ticks if result.settle_ticks < _SETTLE_MAX else result.tick
        if sent_at is not None and started < sent_at:
            self.distrust(f"a MOVE_DONE of axis {axis} seq {result.seq} whose move started at stage tick {started}, "
                          f"before its MOVE was sent (tick {sent_at})")
            return
        # a done the stage replays after losing the first has an old tick; a new one is now
        if result.tick >= self.clock and not self._clock_ok(result.tick, f"a MOVE_DONE of axis {axis}"):
            return
        _bounded_set(self._dones, move, result, _MOVES_KEPT)
        self.done[axis] = result
        self.done_arrival[axis] = self.arrivals

    def _status(self, f: dict, _) -> None:
        self._axis(f["axis"])
        self._half = ("STATUS", f)

    def _status_clock(self, f: dict, previous) -> None:
        axis = self._axis(f["axis"])
        if previous is None or previous[0] != "STATUS" or (previous[1]["axis"], previous[1]["cycle"]) != (
                f["axis"], f["cycle"]):
            return  # not right after its STATUS: a half was lost
        first = previous[1]
        tick = self._extend(f["tick"])
        if not self._clock_ok(tick, f"a STATUS of axis {axis}"):
            return
        self.status[axis] = AxisStatus(
            axis=axis, tick=tick, state=AxisState(first["state"]), faults=Fault(first["faults"]),
            position_counts=first["position"], position_m=first["position"] * COUNT_M, rejected_frames=f["rejected"])
        self.status_count[axis] += 1

    def _fault(self, f: dict, _) -> None:
        axis = self._axis(f["axis"])
        tick = self._extend(f["tick"])
        if self._clock_ok(tick, f"a FAULT of axis {axis}"):
            self.faults[axis] = (self.arrivals, Fault(f["faults"]), AxisState(f["state"]), tick)

    def _pushed(self, f: dict, _) -> None:
        self.pushed[self._axis(f["axis"])] = f["position"]

    # ---- the client's side ------------------------------------------------------
    def expect(self, key: tuple) -> None:
        with self.changed:
            self._replies[key] = None

    def forget(self, key: tuple) -> None:
        with self.changed:
            self._replies.pop(key, None)

    def reply(self, key: tuple):
        return self._replies.get(key)

    def check(self) -> None:
        """Raises what the Notifier's thread ran into (another node: every time)."""
        with self.changed:
            self._expire()
            if self.foreign is not None:
                raise ForeignNode(self.foreign)
            if self.error is not None:
                error, self.error = self.error, None
                raise error

    def wait(self, ready, timeout: float):
        """ready()'s first value that is not None, or None after timeout seconds.
        Raises what the Notifier's thread ran into meanwhile."""
        deadline = time.monotonic() + timeout
        with self.changed:
            while True:
                self.check()
                value = ready()
                if value is not None:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.changed.wait(min(left, ANSWER_GRACE_S) if self._overdrawn else left)

    def settle(self) -> None:
        """check(), once every answer that came before its command has met it or run out of
        time: before a result is handed on."""
        deadline = time.monotonic() + 2 * ANSWER_GRACE_S
        with self.changed:
            while self._overdrawn and self.foreign is None and time.monotonic() < deadline:
                self._expire()
                self.changed.wait(0.01)
            self.check()


__all__ = ["ANSWER_GRACE_S", "CLOCK_SLACK_TICKS", "MAX_CLOCK_RATE", "FrameRouter", "notifier_failed"]
