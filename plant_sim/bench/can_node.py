"""The firmware's CAN interface: command frames in, applied to a Stage; ACK/NACK, events
and status frames out. The frames are those of drivers/protocol/stage.dbc.

No I/O here: the server feeds frames in at batch boundaries and sends what comes back.
A refused command (wrong length, unknown axis, beyond travel, bad parameter, NaN, ...)
is answered by a NACK, changes nothing and is counted. Retries are idempotent per axis:
a command frame equal to the last accepted one with its ID and axis byte is re-acked,
not done again (but for ESTOP, which always acts); a MOVE frame equal to any of the last MOVES_REMEMBERED accepted for its
axis too (a late resend after a newer MOVE or a SET_ZERO must not move the axis again),
and it replays that move's MOVE_DONE if the move has ended. Every move reports its end:
one ended by a fault, ESTOP or CLEAR with MOVE_DONE stopped=1 aborted=1.
"""

from __future__ import annotations

import logging
from collections import OrderedDict

import can

from drivers import protocol
from drivers.protocol import CLOCK_MASK, CONTROLLERS, COUNT_M, NO_AXIS, PID_PARAMS, QUERIES, SMC_PARAMS, ErrorCode

from ..model.any_stage import AnyStage
from ..model.stage import FaultRaised, MoveDone, Pushed, Rejected

log = logging.getLogger(__name__)
_CONTROLLER_NAMES = {number: name for name, number in CONTROLLERS.items()}
_SETTLE_MAX = (1 << 24) - 1
_AXIS_COMMANDS = {i for i, m in protocol.COMMANDS.items() if any(s.name == "axis" for s in m.signals)}
_MOVE = protocol.message("MOVE").frame_id
_ESTOP = protocol.message("ESTOP").frame_id  # never taken for a retry: an emergency stop always acts
MOVES_REMEMBERED = 16  # per axis: the MOVE frames a late resend is recognised by


class StageNode:
    def __init__(self, stage: AnyStage, telemetry: bool = True):
        if abs(stage.params.encoder.resolution - COUNT_M) > 1e-15:
            raise ValueError("the protocol's positions are counts of 0.2 um: the stage's encoder must match")
        self.stage = stage
        self.telemetry = telemetry  # whether a telemetry port is there to trace for
        self.telemetry_divider = 0
        self.status_divider = 0
        self.rejected = 0  # command frames refused with a NACK
        self.ignored = 0  # frames with IDs that are not ours
        self.moves_taken = 0  # bit i: a new MOVE of axis i taken (not a retry, not refused) since the server cleared it
        self._requests = 0  # STATUS_REQUESTs answered while periodic status is off (their cycle)
        self._accepted: dict[tuple[int, int], bytes] = {}  # (command ID, axis byte) -> data of the last frame done
        # axis -> its last accepted MOVE frames (oldest first) -> their MOVE_DONE frames ([] while under way)
        self._moves: dict[str, OrderedDict[bytes, list[can.Message]]] = {a: OrderedDict() for a in stage.axis_names}
        self._handlers = {protocol.message(name).frame_id: handler for name, handler in (
            ("ESTOP", self._estop), ("STOP", self._stop), ("CLEAR", self._clear), ("MOVE", self._move),
            ("OPEN_LOOP", self._open_loop), ("SET_ZERO", self._set_zero), ("PROFILE", self._profile),
            ("CONTROLLER", self._controller), ("SMC_PARAM", self._smc_param), ("PID_PARAM", self._pid_param),
            ("TELEMETRY_RATE", self._telemetry_rate), ("STATUS_RATE", self._status_rate),
            ("STATUS_REQUEST", self._status_request), ("PING", self._ping))}

    # ---- commands ---------------------------------------------------------------
    def handle(self, frame: can.Message) -> list[can.Message]:
        """The frames answering one received frame."""
        handler = self._handlers.get(frame.arbitration_id)
        if frame.is_extended_id or frame.is_error_frame or frame.is_remote_frame or (
                handler is None and frame.arbitration_id not in protocol.COMMAND_RANGE):
            self.ignored += 1
            return []
        data = bytes(frame.data)
        if handler is None:
            return self._nack(frame.arbitration_id, data, ErrorCode.UNKNOWN_COMMAND)
        if len(data) != 8:
            return self._nack(frame.arbitration_id, data, ErrorCode.BAD_LENGTH)
        message, fields = protocol.decode(frame, scaling=True)
        query = message.name in QUERIES
        key = (frame.arbitration_id, data[0] if frame.arbitration_id in _AXIS_COMMANDS else NO_AXIS)
        if not query and frame.arbitration_id != _ESTOP and self._is_retry(key, data):
            return self._ack(frame.arbitration_id, data) + self._replay(key, data)
        try:
            out = handler(fields)
        except Rejected as err:
            return self._nack(frame.arbitration_id, data, ErrorCode(err.code))
        except Exception:  # a bug of ours must not take the firmware down; say so and refuse
            log.exception("command %s %s failed", message.name, data.hex())
            return self._nack(frame.arbitration_id, data, ErrorCode.BAD_PARAMETER)
        if frame.arbitration_id == _MOVE:
            self.moves_taken |= 1 << data[0]
            moves = self._moves[self.stage.axis_names[data[0]]]
            moves[data] = []
            while len(moves) > MOVES_REMEMBERED:
                moves.popitem(last=False)
        elif not query:
            self._accepted[key] = data
        return out if message.name == "PING" else out + self._ack(frame.arbitration_id, data)

    def _move_memory(self, axis_byte: int) -> OrderedDict[bytes, list[can.Message]]:
        if not 0 <= axis_byte < len(self.stage.axis_names):
            return OrderedDict()
        return self._moves[self.stage.axis_names[axis_byte]]

    def _is_retry(self, key: tuple[int, int], data: bytes) -> bool:
        if key[0] == _MOVE:
            return data in self._move_memory(key[1])
        return self._accepted.get(key) == data

    def _replay(self, key: tuple[int, int], data: bytes) -> list[can.Message]:
        """A resent MOVE's MOVE_DONE + MOVE_DONE_TIME, if that move has ended."""
        return list(self._move_memory(key[1]).get(data, [])) if key[0] == _MOVE else []

    def _answer(self, command: int, data: bytes, code: int) -> list[can.Message]:
        """ACK (code 0) or NACK, with the seq and axis bytes of the command as far as it has them."""
        seq = int.from_bytes(data[1:3], "little") if len(data) >= 3 else 0
        axis = (data[0] if data else 0) if command in _AXIS_COMMANDS else NO_AXIS
        return [protocol.encode("ACK", scaling=False, command=command, seq=seq, code=int(code), axis=axis)]

    def _ack(self, command: int, data: bytes) -> list[can.Message]:
        return self._answer(command, data, ErrorCode.OK)

    def _nack(self, command: int, data: bytes, code: ErrorCode) -> list[can.Message]:
        self.rejected += 1
        return self._answer(command, data, code)

    def _axis(self, number: int, allow_all: bool = False) -> str | None:
        if allow_all and number == NO_AXIS:
            return None
        if not 0 <= number < len(self.stage.axis_names):
            raise Rejected(ErrorCode.UNKNOWN_AXIS, f"no axis number {number}")
        return self.stage.axis_names[number]

    def _estop(self, f):
        """Every axis is told to have stopped, so that hosts waiting on a move hear of it at once;
        then the moves it cut short end (MOVE_DONE aborted)."""
        ended = self.stage.estop()
        return [self._fault_frame(name, self.stage.tick) for name in self.stage.axis_names] + self.event_frames(ended)

    def _fault_frame(self, axis: str, tick: int) -> can.Message:
        st = self.stage.status(axis)
        return protocol.encode("FAULT", scaling=False, axis=self.stage.axis_names.index(axis), faults=int(st.faults),
                               state=int(st.state), tick=tick & CLOCK_MASK)

    def _stop(self, f):
        self.stage.stop(self._axis(f["axis"], allow_all=True))
        return []

    def _clear(self, f):
        return self.event_frames(self.stage.clear(self._axis(f["axis"])))

    def _move(self, f):
        self.stage.move(self._axis(f["axis"]), f["target"])
        return []

    def _open_loop(self, f):
        self.stage.open_loop(self._axis(f["axis"]), f["volts"], f["ticks"])
        return []

    def _set_zero(self, f):
        self.stage.set_zero(self._axis(f["axis"]))
        return []

    def _profile(self, f):
        self.stage.set_profile(self._axis(f["axis"]), f["accel"], f["vmax"])
        return []

    def _controller(self, f):
        axis = self._axis(f["axis"])
        if f["controller"] not in _CONTROLLER_NAMES:
            raise Rejected(ErrorCode.BAD_PARAMETER, f"no controller number {f['controller']}")
        self.stage.set_controller(axis, _CONTROLLER_NAMES[f["controller"]])
        return []

    def _set_one(self, f, names, current, apply):
        """One gain of a set: the others as the stage has them now."""
        axis = self._axis(f["axis"])
        if not 0 <= f["param"] < len(names):
            raise Rejected(ErrorCode.BAD_PARAMETER, f"no parameter number {f['param']}")
        wanted = list(current(axis))
        wanted[f["param"]] = float(f["value"])
        apply(axis, *wanted)  # refuses NaN and out-of-range values
        return []

    def _smc_param(self, f):
        return self._set_one(f, SMC_PARAMS, self.stage.smc_gains, self.stage.set_smc)

    def _pid_param(self, f):
        return self._set_one(f, PID_PARAMS, self.stage.pid_gains, self.stage.set_pid)

    def _telemetry_rate(self, f):
        self.telemetry_divider = f["divider"]
        if self.telemetry:
            self.stage.enable_trace(self.telemetry_divider, landing=f["landing_divider"])
        return []

    def _status_rate(self, f):
        self.status_divider = f["divider"]
        return []

    def _status_request(self, f):
        return self.status_frames([self._axis(f["axis"])])

    def _ping(self, f):
        return [protocol.encode("PONG", scaling=False, seq=f["seq"], tick=self.stage.tick & ((1 << 48) - 1))]

    # ---- what the stage says by itself ---------------------------------------------
    def event_frames(self, events) -> list[can.Message]:
        out = []
        for event in events:
            axis = self.stage.axis_names.index(event.axis)
            if isinstance(event, MoveDone):
                moves = self._moves[event.axis]
                move = next(reversed(moves), None)  # the move that ended is the last one accepted
                seq = int.from_bytes(move[1:3], "little") if move else 0
                frames = [
                    protocol.encode("MOVE_DONE", scaling=False, axis=axis, seq=seq, fine_tune_loops=event.fine_tune_loops,
                                    stopped=int(event.stopped), aborted=int(event.aborted),
                                    position=event.position_counts),
                    protocol.encode("MOVE_DONE_TIME", scaling=False, seq_low=seq & 0xFF,
                                    settle_ticks=min(event.settle_ticks, _SETTLE_MAX), tick=event.tick & CLOCK_MASK)]
                if move:
                    moves[move] = frames
                out += frames
            elif isinstance(event, FaultRaised):
                out.append(self._fault_frame(event.axis, event.tick))
            elif isinstance(event, Pushed):
                out.append(protocol.encode("PUSHED", scaling=False, axis=axis, position=event.position_counts))
        return out

    def status_frames(self, axes=None) -> list[can.Message]:
        """STATUS + STATUS_CLOCK of each axis. With periodic status on, `cycle` is the number of
        the status period (stage clock // divider, low 8 bits): periodic ones count up by 1,
        so a skipped period shows as a gap; a requested one repeats the last period's number.
        With it off, `cycle` counts the requests."""
        if self.status_divider:
            cycle = (self.stage.tick // self.status_divider) & 0xFF
        else:
            self._requests += 1
            cycle = self._requests & 0xFF
        out = []
        for name in axes or self.stage.axis_names:
            st = self.stage.status(name)
            axis = self.stage.axis_names.index(name)
            out.append(protocol.encode("STATUS", scaling=False, axis=axis, state=int(st.state), faults=int(st.faults),
                                       cycle=cycle, position=st.position_counts))
            out.append(protocol.encode("STATUS_CLOCK", scaling=False, axis=axis, cycle=cycle,
                                       rejected=self.rejected & 0xFFFF, tick=st.tick & CLOCK_MASK))
        return out


__all__ = ["StageNode"]
