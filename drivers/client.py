"""StageClient: the stage over any python-can bus, as blocking calls with timeouts.

    with StageClient.open(interface="slcan", channel="/dev/ttyACM0", bitrate=1_000_000) as stage:
        stage.set_controller("X", "smc-ft")
        done = stage.move_and_wait("X", 5e-3)

Every command waits for its ACK and is sent again with the same seq while none comes: the
stage re-acks a repeated frame without doing it twice. The first resend is after `resend_s`
(0.1 s: a lost frame costs that, not a whole timeout), each later one after twice the wait
before, at most `timeout` (1 s); the command is given up (StageTimeout) after
`timeout` x (1 + `retries`) s without an answer (4 s).
A NACK raises CommandRejected. Timeouts are wall-clock seconds; the stage's own times
(ticks, settle times) are stage clock. Answers one stage could not have sent (see
drivers.router) raise ForeignNode from then on: no result is returned past them.

python-can gives a bus one Notifier: a program that has one on the bus already hands it
over (`StageClient(bus, notifier=notifier)`); the client adds its listeners to it and takes
them off again on close(), leaving the notifier running. Without one the client makes its
own and stops it on close().
"""

from __future__ import annotations

import contextlib
import math
import random
import threading
import time
from collections.abc import Callable

import can
from cantools.database.errors import EncodeError

from . import protocol
from .errors import CommandRejected, ForeignCommand, ForeignNode, MoveStopped, StageError, StageFault, StageTimeout, TargetOutOfRange
from .protocol import AXES, CONTROLLERS, NO_AXIS, PID_PARAMS, SMC_PARAMS, AxisState, ErrorCode
from .results import AxisStatus, MoveResult
from .router import FrameRouter

SOFT_LIMIT_M = 39.5e-3  # the paper's stage, from SET_ZERO; a station file's [stage] soft_limit_mm sets another
CLOCK_STALE_S = 30.0  # 2**31 ticks pass in ~3.6 min of an idle simulator at 1000x: re-read the clock well before
_BUSY = (AxisState.MOVING, AxisState.SETTLING)


class _Move:
    def __init__(self, frame: can.Message, seq: int, target_m: float, arrival: int):
        self.frame, self.seq, self.target_m, self.arrival = frame, seq, target_m, arrival
        self.stop_sent = False  # whether this client asked for it to stop


class _Serialised(can.Listener):
    """A listener called from the Notifier's thread and the sender's, one at a time."""

    def __init__(self, listener: can.Listener):
        self.listener, self._lock = listener, threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self.listener(msg)

    def on_error(self, exc: Exception) -> None:
        self.listener.on_error(exc)  # the bus failed: a listener waiting on frames hears of it

    def stop(self) -> None:
        self.listener.stop()


RESEND_S = 0.1  # the first wait for an answer before a command is sent again


def resend_waits(first_s: float, longest_s: float):
    """The waits between sends of a command that gets no answer: first_s, then each twice the
    one before, at most longest_s (without end: the caller keeps its own deadline)."""
    wait_s = min(first_s, longest_s)
    while True:
        yield wait_s
        wait_s = min(2 * wait_s, longest_s)


class StageClient:
    def __init__(self, bus: can.BusABC, *, timeout: float = 1.0, retries: int = 3, resend_s: float = RESEND_S,
                 before_blocking: Callable[[float], bool] | None = None, notifier: can.Notifier | None = None):
        self.bus = bus
        self.timeout = timeout  # s: the longest wait between two sends of an unanswered command
        self.retries = retries  # an answer is given up on after timeout * (1 + retries) s
        self.resend_s = resend_s  # s: the first resend's wait (resend_waits)
        # called with the wait's timeout (s) before waiting for the stage to act by itself (a move
        # to end); True when the stage may have said something meanwhile (look again at once).
        # A stage whose clock runs only when told to (a simulator in lockstep) is told here.
        self.before_blocking = before_blocking
        # (MOVE frames, timeout_s) -> frames of another protocol to go out right after a burst of MOVEs
        # that are waited for next (move_together's then_wait_s): a simulator's grant to their end
        # (rig.lockstep), its answer then taken by before_blocking. None: nothing goes with them.
        self.grant_ahead: Callable[[list[can.Message], float], list[can.Message]] | None = None
        self._ahead_sent = False  # grant_ahead's frames went out, and before_blocking has not been asked since
        self.travel_limits_m = (-SOFT_LIMIT_M, SOFT_LIMIT_M)  # targets outside are refused before sending
        self._router = FrameRouter()
        if notifier is not None and bus not in (notifier.bus if isinstance(notifier.bus, tuple) else (notifier.bus,)):
            raise ValueError("the notifier given does not serve this client's bus")
        self._owns_notifier = notifier is None
        self._notifier = can.Notifier(bus, [self._router], timeout=0.1) if notifier is None else notifier
        if notifier is not None:
            notifier.add_listener(self._router)
        self._seq = random.randrange(1 << 16)  # a fresh client should not repeat the last one's seq
        self._last_seq: dict[int, int] = {}  # per command ID: never send the same seq twice in a row
        self._moves: dict[str, _Move] = {}
        self._lock = threading.RLock()  # one exchange at a time
        self._owns_bus = False
        self._closed = False
        self._clock_read: tuple[int, int] | None = None  # (router arrivals, stage tick) of the last PONG
        self._busy_read: tuple[int, dict[str, bool]] | None = None  # (router arrivals, axis -> busy): clock_read_otherwise
        self._sent_listeners: dict[can.Listener, _Serialised] = {}

    @classmethod
    def open(cls, interface: str | None = None, channel=None, bitrate: int | None = None, **kwargs) -> StageClient:
        """can.Bus(...) with these arguments; what is None comes from python-can's own
        configuration (CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, ~/.can). The client
        shuts that bus down on close()."""
        given = {"interface": interface, "channel": channel, "bitrate": bitrate}
        config = can.util.load_config(config={k: v for k, v in given.items() if v is not None} | kwargs)
        bus: can.BusABC
        if config.get("interface") == "slcan" and config.get("channel"):  # python-can's, reading whole lines
            from .slcan import SlcanBus

            config.pop("interface")
            bus = SlcanBus(config.pop("channel"), **config)
        else:
            bus = can.Bus(**config)
        client = cls(bus)
        client._owns_bus = True
        return client

    def add_listener(self, listener: can.Listener) -> None:
        """Another listener of this bus (a can.Logger, say), on the same Notifier. It also
        gets the frames this client sends (is_rx False), so a log holds both directions;
        the two threads that feed it take turns."""
        locked = _Serialised(listener)
        self._notifier.add_listener(locked)
        self._sent_listeners[listener] = locked

    def remove_listener(self, listener: can.Listener) -> None:
        self._notifier.remove_listener(self._sent_listeners.pop(listener))

    def _send(self, frames: list[can.Message], alongside: list[can.Message] | None = None) -> None:
        """Commands out together, and `alongside` (another protocol's frames: neither routed nor logged
        as the client's) right after them: in one write where the bus can (drivers.slcan's send_all),
        else one by one. A frame the bus would not take is as if lost on the bus (sent again)."""
        for frame in frames:
            self._router.sent(frame)  # before: its answer may come at once
        out = frames + (alongside or [])
        sent_ok = []
        if len(out) > 1 and hasattr(self.bus, "send_all"):
            with contextlib.suppress(can.CanError):
                self.bus.send_all(out)
                sent_ok = frames
        else:
            for i, frame in enumerate(out):
                with contextlib.suppress(can.CanError):
                    self.bus.send(frame)
                    if i < len(frames):
                        sent_ok.append(frame)
        for frame in sent_ok if self._sent_listeners else ():
            sent = can.Message(timestamp=time.time(), arbitration_id=frame.arbitration_id, data=frame.data,
                               is_extended_id=frame.is_extended_id, is_rx=False, channel=frame.channel)
            for locked in list(self._sent_listeners.values()):
                locked(sent)

    def last_push(self, axis: str) -> int | None:
        """Where a hand last left `axis` (encoder counts, from its PUSHED event), or None."""
        return self._router.pushed.get(axis)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._owns_notifier:
                self._notifier.stop()  # stops its listeners too: a trace file on a full disk raises here
            else:  # someone else's: it goes on without this client
                for listener in [self._router, *self._sent_listeners.values()]:
                    self._notifier.remove_listener(listener)
                self._sent_listeners.clear()
        finally:
            if self._owns_bus:
                self.bus.shutdown()

    def __enter__(self) -> StageClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- exchanges --------------------------------------------------------------
    def _frame(self, name: str, **fields) -> tuple[can.Message, int]:
        frame_id = protocol.message(name).frame_id
        self._seq = (self._seq + 1) & 0xFFFF
        if self._seq == self._last_seq.get(frame_id):
            self._seq = (self._seq + 1) & 0xFFFF
        self._last_seq[frame_id] = self._seq
        try:
            return protocol.encode(name, seq=self._seq, **fields), self._seq
        except (EncodeError, OverflowError, ValueError) as err:
            raise ValueError(f"{name} {fields} does not fit the protocol: {err}") from None

    def _exchange(self, frame: can.Message, key: tuple, what: str):
        """Send until the reply `key` comes; returns it."""
        return self._exchange_all([(frame, key, what)])[0]

    def _exchange_all(self, exchanges: list[tuple[can.Message, tuple, str]], alongside: list[can.Message] | None = None
                      ) -> list:
        """Send every (frame, reply key, what) at once, then each again whose reply has not come
        within the timeout (`retries` times): several commands cost one round trip, not one
        each. `alongside`: frames that go out once, right after the first sends. Returns the
        replies in order."""
        router = self._router
        keys = [key for _, key, _ in exchanges]
        for key in keys:
            router.expect(key)

        def unanswered() -> list[int]:
            return [i for i, key in enumerate(keys) if router.reply(key) is None]

        given_up = self.timeout * (1 + self.retries)
        deadline, sends = time.monotonic() + given_up, 0
        try:
            for wait_s in resend_waits(self.resend_s, self.timeout):
                self._send([exchanges[i][0] for i in unanswered()], alongside)
                alongside = None
                sends += 1
                router.wait(lambda: None if unanswered() else True, max(0.0, min(wait_s, deadline - time.monotonic())))
                if not unanswered():
                    return [router.reply(key) for key in keys]
                if time.monotonic() >= deadline:
                    break
            what = exchanges[unanswered()[0]][2]
        finally:
            for key in keys:
                router.forget(key)
        raise StageTimeout(f"no answer from the stage to {what} within {given_up:g} s ({sends} sends)")

    def _command(self, name: str, axis_name: str | None = None, frame: tuple[can.Message, int] | None = None,
                 **fields) -> int:
        """Send a command and wait for its ACK; CommandRejected on a NACK. Returns its seq."""
        return self._commands([(name, axis_name, frame, fields)])[0]

    def _commands(self, commands: list[tuple[str, str | None, tuple[can.Message, int] | None, dict]],
                  alongside: list[can.Message] | None = None) -> list[int]:
        """Send several commands (name, axis, frame or None, fields) at once (and `alongside` after
        them, once) and wait for every ACK; CommandRejected on the first NACK (in their order).
        Returns their seqs."""
        with self._lock:
            exchanges, described = [], []
            for name, axis_name, frame, fields in commands:
                if axis_name is not None:
                    fields = fields | {"axis": self._axis_number(axis_name)}
                message, seq = frame or self._frame(name, **fields)
                what = f"{name}{' ' + axis_name if axis_name else ''} (seq {seq})"
                exchanges.append((message, ("ACK", message.arbitration_id, seq), what))
                described.append((name, what, fields, seq))
            codes = self._exchange_all(exchanges, alongside)
            for code, (name, what, fields, _) in zip(codes, described):
                if code != ErrorCode.OK:
                    code = ErrorCode(code) if code in ErrorCode._value2member_map_ else code
                    raise CommandRejected(code, f"the stage refused {what} {_describe(fields)}", command=name, fields=fields)
            return [seq for *_, seq in described]

    @staticmethod
    def _axis_number(axis: str) -> int:
        if axis not in AXES:
            raise ValueError(f"no axis {axis!r}: the stage has {', '.join(AXES)}")
        return AXES.index(axis)

    # ---- the API ----------------------------------------------------------------
    def _know_the_clock(self) -> None:
        """Ping when the stage clock was not heard for a while, so that the 32-bit clocks
        of the next answers extend correctly."""
        if time.monotonic() - self._router.clock_heard > CLOCK_STALE_S:
            self.ping()

    def ping(self) -> int:
        """The stage clock, in ticks."""
        with self._lock:
            frame, seq = self._frame("PING")
            tick = self._exchange(frame, ("PONG", seq), f"PING (seq {seq})")
            self._clock_read = (self._router.arrivals, tick)
            return tick

    def distrust(self, seen: str) -> ForeignNode:
        """Another node gave itself away (`seen`: how; told by a listener of this bus that knows other
        frames than the stage's, rig.lockstep's): every call raises ForeignNode from now on."""
        return self._router.distrust(seen)

    def frames_heard(self) -> int:
        """How many frames of the stage's protocol were routed so far (orders readings with them)."""
        return self._router.arrivals

    def frame_between(self) -> None:
        """A frame of another protocol came from the stage's side, in order with the stage's own (told by a
        listener of this bus that knows it: rig.lockstep's SIM_CLOCK): no two-frame answer spans it."""
        self._router.break_pairs()

    def clock_read_otherwise(self, tick: int, heard_after: int, busy: dict[str, bool]) -> None:
        """A reading of the stage that came otherwise than in a PONG or a STATUS, in order with the
        stage's other frames, after the first `heard_after` of them (a simulator's SIM_CLOCK,
        rig.lockstep): the clock at `tick` and whether each axis was moving or settling there. It
        counts as a PONG's for check_move and clock_reaching (as long as no later PONG read further)
        and as a STATUS of each axis for the confirmation of a MOVE_DONE that came before it."""
        read = self._clock_read
        if read is None or tick >= read[1]:
            self._clock_read = (heard_after, int(tick))
        self._busy_read = (heard_after, dict(busy))

    def clock_reaching(self, tick: int) -> int:
        """The stage's clock: the last PONG's if that had reached `tick` (no round trip), else
        read afresh with a PING."""
        read = self._clock_read
        if read is not None and read[1] >= tick:
            return read[1]
        return self.ping()

    def move(self, axis: str, target_m: float) -> int:
        """Start a move to an absolute target; returns its seq once the stage has taken it."""
        return self.move_together({axis: target_m})[axis]

    def move_together(self, targets: dict[str, float], then_wait_s: float | None = None) -> dict[str, int]:
        """move() of several axes at once ({axis: target}): every MOVE goes out before their
        ACKs are waited for, one round trip for all. Every target is checked before any is sent.
        Returns each axis' move seq once the stage has taken them all. `then_wait_s`: the caller
        waits for these moves next (wait_together, that timeout) before anything else; where the
        stage's clock is granted (grant_ahead), the grant to their end goes out with the MOVEs."""
        for axis, target_m in targets.items():
            TargetOutOfRange.check(axis, target_m, self.travel_limits_m)
            self._axis_number(axis)
        with self._lock:
            self._know_the_clock()
            commands: list[tuple[str, str | None, tuple[can.Message, int] | None, dict]] = []
            for axis, target_m in targets.items():
                frame, seq = self._frame("MOVE", axis=self._axis_number(axis), target=target_m)
                self._router.done.pop(axis, None)
                self._moves[axis] = _Move(frame, seq, target_m, self._router.arrivals)
                commands.append(("MOVE", axis, (frame, seq), {"target": target_m}))
            ahead = self.grant_ahead([move.frame for move in (self._moves[axis] for axis in targets)], then_wait_s) \
                if then_wait_s is not None and self.grant_ahead is not None else []
            seqs = self._commands(commands, ahead)
            self._ahead_sent = bool(ahead)  # (a refused MOVE: its answer is taken by the clock's next request)
            return dict(zip(targets, seqs))

    def wait_done(self, axis: str, timeout_s: float = 30.0) -> MoveResult:
        """Wait (wall-clock timeout_s) for the last move of `axis` to end. StageFault if the
        axis faults or is emergency-stopped meanwhile. The done is confirmed by a status
        round trip before it is returned (see _confirmed)."""
        return self.wait_together([axis], timeout_s)[axis]

    def wait_together(self, axes, timeout_s: float = 30.0) -> dict[str, MoveResult]:
        """wait_done() of several axes ({axis: result}, each within timeout_s of its own wait),
        their dones confirmed by one status round trip for all."""
        if self._ahead_sent and self.before_blocking is not None:  # the grant sent ahead: its answer first,
            self._ahead_sent = False  # and with it the dones that came before it (and their confirmation)
            self.before_blocking(timeout_s)
        return self._confirmed({axis: self._ended(axis, timeout_s) for axis in dict.fromkeys(axes)})

    def _ended(self, axis: str, timeout_s: float) -> MoveResult:
        """The done of the last move of `axis`, not yet confirmed (wait_done's wait)."""
        move = self._moves.get(axis)
        if move is None:
            raise StageError(f"no move of axis {axis} to wait for")
        deadline = time.monotonic() + timeout_s
        router = self._router
        polls = resend_waits(self.resend_s, self.timeout)  # silence this long: ask the stage

        def ended():
            done = router.done.get(axis)
            if done is not None and done.seq == move.seq:
                return done
            fault = router.faults.get(axis)
            if fault is not None and fault[0] > move.arrival:
                return fault
            return None

        while True:
            left = deadline - time.monotonic()
            if self.before_blocking is not None and left > 0 and router.wait(ended, 0.0) is None \
                    and self.before_blocking(left):
                continue
            outcome = router.wait(ended, max(0.0, min(left, next(polls))))
            if isinstance(outcome, MoveResult) and outcome.aborted:  # a fault, ESTOP or CLEAR ended it
                fault = router.faults.get(axis)
                if fault is None or fault[0] <= move.arrival:  # its FAULT frame was lost, or a CLEAR ended it
                    status = self.status(axis)
                    faults, state, tick = status.faults, status.state, outcome.tick
                else:
                    _, faults, state, tick = fault
                raise StageFault(axis, faults, state, f"axis {axis}: the move (seq {move.seq}) to "
                                                      f"{move.target_m * 1e3:.4f} mm was aborted ({state.name}, {faults!r}) "
                                                      f"at stage tick {tick}", tick=tick)
            if isinstance(outcome, MoveResult):
                if outcome.stopped and not move.stop_sent:
                    raise MoveStopped(f"axis {axis}: the move (seq {move.seq}) to {move.target_m * 1e3:.4f} mm was "
                                      f"stopped at stage tick {outcome.tick} by a STOP this rig did not send "
                                      f"(another host commands the stage)")
                return outcome
            if outcome is not None:
                _, faults, state, tick = outcome
                raise StageFault(axis, faults, state, tick=tick)
            if left <= 0:
                raise StageTimeout(f"axis {axis}: move (seq {move.seq}) to {move.target_m * 1e3:.4f} mm "
                                   f"not done within {timeout_s:g} s")
            # nothing for a while: ask the stage, and if the move has ended, have it replay the done
            status = self.status(axis)
            if status.state in (AxisState.FAULT, AxisState.ESTOP):
                raise StageFault(axis, status.faults, status.state, tick=status.tick)
            if status.state not in _BUSY:
                self._command("MOVE", axis, frame=(move.frame, move.seq))

    def _confirmed(self, dones: dict[str, MoveResult]) -> dict[str, MoveResult]:
        """The stage answers in order: once it has answered a STATUS_REQUEST sent after the
        done came, whatever it sent before (a second ACK, its own, different, done) is in
        and has been checked. A done while the stage still runs that move is not its own."""
        arrivals = {axis: self._router.done_arrival.get(axis, 0) for axis in dones}
        busy_read = self._busy_read
        read = {axis: busy_read[1][axis] for axis in dones if busy_read is not None and busy_read[0] >= arrivals[axis]}
        asked = self.status_together([axis for axis in dones if axis not in read]) if len(read) < len(dones) else {}
        busy = read | {axis: status.state in _BUSY for axis, status in asked.items()}
        for axis, done in dones.items():
            if busy[axis] and self._router.moved.get(axis, 0) <= arrivals[axis]:
                when = f"stage tick {asked[axis].tick}" if axis in asked else "a later reading"
                raise self._router.distrust(f"a MOVE_DONE of axis {axis} seq {done.seq} at stage tick {done.tick} "
                                            f"while the stage still moves it ({when})")
        self._router.settle()
        return dones

    def check(self) -> None:
        """Raises ForeignNode if anything the stage's IDs carried until now (a ping's round
        trip) could not have come from the one stage; else returns."""
        self.ping()
        self._router.settle()

    def check_move(self, axis: str, read_at: int | None = None) -> None:
        """Before the last move of `axis` is scored: raises if it can no longer be trusted.
        A ping first, so that all the stage sent until now has come: another node answering
        (ForeignNode), or a fault or emergency stop of the axis since the move began
        (StageFault, with the stage tick). With `read_at`, the stage tick its measurement was
        read at, a PONG that came since the move began, from that tick or later, already showed
        that (the stage answers in order): no new PING is asked for. (Only the stage's own
        answers count: the router tells a second node's PONG from its, as for the PING here.)"""
        move = self._moves.get(axis)
        read = self._clock_read
        if read_at is not None and move is not None and read is not None and read[0] > move.arrival \
                and read[1] >= read_at:
            self._router.settle()
        else:
            self.check()
        fault = self._router.faults.get(axis)
        if move is not None and fault is not None and fault[0] > move.arrival:
            _, faults, state, tick = fault
            raise StageFault(axis, faults, state, tick=tick)
        other = self._router.other_host.get(axis)
        if move is not None and other is not None:  # during the move, or a lasting change before it
            when = "while this rig measured" if other[0] > move.arrival else \
                "to the stage (a controller, gain, profile, zero or move of its own) before this rig measured"
            raise ForeignCommand(f"axis {axis}: another host sent {other[1]} {when} the move (seq {move.seq}) to "
                                 f"{move.target_m * 1e3:.4f} mm: not scored")

    def move_and_wait(self, axis: str, target_m: float, timeout_s: float = 30.0) -> MoveResult:
        self.move(axis, target_m)
        return self.wait_done(axis, timeout_s)

    def status(self, axis: str) -> AxisStatus:
        """Asks the stage (STATUS_REQUEST): its answer comes before the ACK."""
        return self.status_together([axis])[axis]

    def status_together(self, axes) -> dict[str, AxisStatus]:
        """status() of several axes, their requests sent at once (one round trip for all)."""
        axes = list(dict.fromkeys(axes))
        for axis in axes:
            self._axis_number(axis)
        with self._lock:
            self._know_the_clock()
        got: dict[str, AxisStatus] = {}
        for _ in range(1 + self.retries):
            wanted = [axis for axis in axes if axis not in got]
            before = {axis: self._router.status_count[axis] for axis in wanted}
            self._commands([("STATUS_REQUEST", axis, None, {}) for axis in wanted])
            got |= {axis: self._router.status[axis] for axis in wanted if self._router.status_count[axis] > before[axis]}
            if len(got) == len(axes):
                return {axis: got[axis] for axis in axes}
        missing = ", ".join(axis for axis in axes if axis not in got)
        raise StageTimeout(f"no STATUS of axis {missing} from the stage after {1 + self.retries} requests")

    def set_profile(self, axis: str, accel_m_s2: float, vmax_m_s: float) -> None:
        self._command("PROFILE", axis, accel=accel_m_s2, vmax=vmax_m_s)

    def set_controller(self, axis: str, name: str) -> None:
        if name not in CONTROLLERS:
            raise ValueError(f"controller {name!r} is not one of {', '.join(CONTROLLERS)}")
        self._command("CONTROLLER", axis, controller=name)

    def set_smc_params(self, axis: str, p1: float, p2: float, mu: float, d: float) -> None:
        for param, value in zip(SMC_PARAMS, (p1, p2, mu, d)):
            self._command("SMC_PARAM", axis, param=param, value=float(value))

    def set_pid_params(self, axis: str, kp: float, ki: float, kd: float) -> None:
        for param, value in zip(PID_PARAMS, (kp, ki, kd)):
            self._command("PID_PARAM", axis, param=param, value=float(value))

    def stop(self, axis: str | None = None) -> None:
        """Stop the move of one axis, or of every axis, on its deceleration ramp."""
        for name, move in self._moves.items():
            if axis is None or name == axis:
                move.stop_sent = True
        if axis is None:
            self._command("STOP", axis=NO_AXIS)
        else:
            self._command("STOP", axis)

    def estop(self) -> None:
        self._command("ESTOP")

    def clear(self, axis: str) -> None:
        self._command("CLEAR", axis)

    def set_zero(self, axis: str) -> None:
        self._command("SET_ZERO", axis)

    def open_loop(self, axis: str, volts: float, ticks: int) -> None:
        """Drive test: `volts` for `ticks` samples with no feedback, then 0 V until clear()."""
        self._command("OPEN_LOOP", axis, volts=volts, ticks=int(ticks))

    def set_telemetry_rate(self, divider_ticks: int, landing_ticks: int = 0) -> None:
        """A telemetry frame every divider_ticks of stage clock; 0 = off. While an axis lands
        (from the end of its profile to its MOVE_DONE) one every landing_ticks too (1: every
        tick; 0: no more often)."""
        self._command("TELEMETRY_RATE", divider=int(divider_ticks), landing_divider=int(landing_ticks))

    def set_status_rate(self, divider_ticks: int) -> None:
        """Periodic STATUS of every axis every divider_ticks of stage clock; 0 = off."""
        self._command("STATUS_RATE", divider=int(divider_ticks))


def _describe(fields: dict) -> str:
    shown = {k: v for k, v in fields.items() if k != "axis"}
    return "(" + ", ".join(f"{k}={v:g}" if isinstance(v, float) and math.isfinite(v) else f"{k}={v}"
                           for k, v in shown.items()) + ")" if shown else ""


__all__ = ["SOFT_LIMIT_M", "StageClient"]
