"""The rig's hold on a simulated stage's clock (plant_sim/simulator.dbc): in lockstep the
stage runs only while the rig is waiting on it, up to the next event or the tick the
rig waits for, so every command lands at a tick fixed by the command sequence alone and
the same seed gives the same results, ticks included, however busy the host is.

    clock = LockstepClock(client)
    clock.start()                       # power-up state of the seed, tick 0, held
    client.before_blocking = clock.run_to_event
    telemetry.before_blocking = clock.run_to_trace_row   # a drivers.TelemetryReader

`DirectClock` asks the same of a stage with no bus (plant_sim.bench.direct, the campaigns'):
the same grants, granted by the same rule, so a campaign's unit and its replay over the
bus give the same rows, bit for bit.
"""

from __future__ import annotations

import random
import threading
import time

import can

from drivers import StageClient
from drivers.client import resend_waits
from drivers.errors import ForeignNode, StageTimeout
from drivers.protocol import AXES, TICK_S
from drivers.router import notifier_failed
from plant_sim.bench import sim_protocol
from plant_sim.bench.sim_protocol import UNTIL_MAX

SPAN_S = 30.0  # at most this much stage time per grant to the next event
SLOWEST = 4.0  # x real time: plant-sim in lockstep runs 50-250x here; slower than this for a whole grant is frozen
TRACE_DIVIDER_MAX = 1 << 16  # ticks between telemetry rows at most (TELEMETRY_RATE's divider is 16 bits)
GIVEN_KEPT = 64  # answers remembered, to tell a forged second one from a retry's


class StageClock:
    """What the rig grants, and when; `_request` carries a SIM_CONTROL's fields to the stage
    and returns its SIM_CLOCK answer once the granted time has run."""

    tick = 0  # where the stage clock stands (it moves only when granted)

    def _request(self, **fields) -> dict:
        raise NotImplementedError

    def start(self) -> int:
        """Reset the stage to its seed's power-up state and hold its clock there."""
        return self._request(lockstep=1, reset=1, until=0)["tick"]

    def run_to_event(self, timeout_s: float = SPAN_S) -> bool:
        """Let the stage run to its next event that leaves no move under way (at most timeout_s of
        stage time); True if one came."""
        return bool(self._request(**self._to_event(timeout_s))["event"])

    def _to_event(self, timeout_s: float) -> dict:
        span = int(min(timeout_s, SPAN_S) / TICK_S) + 1
        return {"lockstep": 1, "stop_on_event": 1, "until": self.tick + span}

    def run_to_trace_row(self, tick: int) -> None:
        """Let the stage run until it has sent the telemetry frame at or after `tick`, and the one
        after it: the reader hands a frame out only once the next one shows that its tick fits."""
        self._request(lockstep=1, trace_rows=2, until=max(int(tick), self.tick))

    def release(self) -> None:
        """Back to free running (the stage stays as it is)."""
        self._request(lockstep=0)


class DirectClock(StageClock):
    """The lockstep of a stage in this process (a plant_sim.bench.direct.DirectStage)."""

    def __init__(self, direct):
        self.direct = direct
        self.tick = direct.stage.tick

    def _request(self, **fields) -> dict:
        if fields.get("reset"):
            self.direct.reset()
        answer = self.direct.grant(fields.get("until", 0), bool(fields.get("stop_on_event")), fields.get("trace_rows", 0)) \
            if fields.get("lockstep") else {"tick": self.direct.stage.tick, "event": False}
        self.tick = answer["tick"]
        return answer


class LockstepClock(StageClock, can.Listener):
    """The lockstep of a simulated stage over the bus (SIM_CONTROL / SIM_CLOCK frames).

    A plan's step (StageClient.move_together with then_wait_s) sends the grant to the moves' end
    in the same burst as its MOVEs (`grant_ahead`), saying which axes they move: the simulator runs
    it only if it took a new MOVE of just those axes since the last SIM_CONTROL (SIM_CONTROL.moves),
    so a MOVE lost or refused on the way holds the clock (SIM_CLOCK.held) until the client has
    resent it, and the step lands where it would have without the burst, at one round trip fewer."""

    def __init__(self, client: StageClient) -> None:
        self.client = client  # its timeout and retries are ours too
        self.tick = 0
        self.stage_seed: int | None = None  # the seed plant-sim said it draws the stage from (SIM_SEED), at a reset
        self._seq = random.randrange(1 << 16)
        self._answers: dict[int, dict] = {}
        self._bus_error: Exception | None = None  # receiving failed (the bus was shut down, say)
        self._foreign: ForeignNode | None = None  # another node spoke for the simulator, or to it
        self._given: dict[int, bytes] = {}  # seq -> the answer returned for it (recent ones): a different second is forged
        self._changed = threading.Condition()
        self._ahead: tuple[int, can.Message, dict] | None = None  # a grant sent with a burst: its answer not taken yet
        client.add_listener(self)
        client.grant_ahead = self.grant_ahead

    def on_error(self, exc: Exception) -> None:
        with self._changed:
            self._bus_error = exc
            self._changed.notify_all()

    def _distrust(self, seen: str) -> None:
        """Another node speaks for the simulator or to it: this and every call of the client raise ForeignNode."""
        with self._changed:
            if self._foreign is None:
                self._foreign = self.client.distrust(seen)
            self._changed.notify_all()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == sim_protocol.CONTROL.frame_id:  # never this rig's own: a bus does not hand back its sends
            fields = sim_protocol.decode(msg)
            self._distrust(f"another host sent the simulator a SIM_CONTROL ({fields or bytes(msg.data).hex()}): "
                           "its clock and its reset are this rig's alone")
            return
        if msg.arbitration_id in (sim_protocol.SEED.frame_id, sim_protocol.CLOCK.frame_id):
            # the simulator sends it between batches of the stage's frames, never inside a pair: a second half
            # after it is not the stage's (its own was lost, and another node's came in its place)
            self.client.frame_between()
        if msg.arbitration_id == sim_protocol.SEED.frame_id:
            if (seed := sim_protocol.decode(msg)) is not None:
                self.stage_seed = int(seed["seed"])
            return
        if msg.arbitration_id != sim_protocol.CLOCK.frame_id:  # (is_rx is False for a vcan0 stage's frames)
            return
        fields = sim_protocol.decode(msg)
        if fields is not None:
            given = self._given.get(fields["seq"])
            waiting = self._answers.get(fields["seq"])  # (an answer not taken yet: a grant sent ahead's)
            if given is None and waiting is not None and not waiting["running"]:
                given = waiting["data"]
            if given is not None and not fields["running"] and given != bytes(msg.data):
                self._distrust(f"a second, different SIM_CLOCK for seq {fields['seq']} ({fields}): one simulator "
                               f"answers each SIM_CONTROL once (a retry again with the same answer)")
                return
            fields["heard_after"] = self.client.frames_heard()  # (the router has routed all that came before it)
            fields["data"] = bytes(msg.data)
            with self._changed:
                self._answers[fields["seq"]] = fields
                self._changed.notify_all()

    def grant_ahead(self, moves: list[can.Message], timeout_s: float) -> list[can.Message]:
        """The SIM_CONTROL of run_to_event(timeout_s), to go out right after these MOVE frames, whose
        ACKs the client does not wait for first. The next run_to_event (or any request) takes its answer."""
        self._take_ahead()
        axes = 0
        for move in moves:
            axes |= 1 << move.data[0]
        fields = self._to_event(timeout_s) | {"moves": axes}
        seq, frame = self._control(fields)
        self._ahead = (seq, frame, fields)
        return [frame]

    def run_to_event(self, timeout_s: float = SPAN_S) -> bool:
        if self._ahead is not None:
            answer = self._take_ahead()
            if answer is not None and not answer["held"]:
                return bool(answer["event"])
        return super().run_to_event(timeout_s)

    def _take_ahead(self) -> dict | None:
        """The answer to the grant sent ahead, if one was (None if not)."""
        ahead, self._ahead = self._ahead, None
        return None if ahead is None else self._exchange(*ahead, sent=True)

    def _control(self, fields: dict) -> tuple[int, can.Message]:
        self._seq = (self._seq + 1) & 0xFFFF
        with self._changed:
            self._answers.pop(self._seq, None)
        return self._seq, sim_protocol.encode(sim_protocol.CONTROL, seq=self._seq, **fields)

    def _request(self, **fields) -> dict:
        """Send a SIM_CONTROL until its SIM_CLOCK comes (see _exchange); returns it."""
        self._take_ahead()
        seq, frame = self._control(fields)
        return self._exchange(seq, frame, fields)

    def _exchange(self, seq: int, frame: can.Message, fields: dict, sent: bool = False) -> dict:
        """Send a SIM_CONTROL (unless `sent` already) until its SIM_CLOCK comes, resending it after
        each silence as the client resends a command (drivers.client.resend_waits; a retry is
        answered "still running" while the clock runs to it); returns it. StageTimeout after as
        long a silence as the client allows a command."""
        given_up = self.client.timeout * (1 + self.client.retries)
        # the furthest the clock can be when it answers, and how long that may take (SLOWEST)
        furthest = 0 if fields.get("reset") else UNTIL_MAX if not fields.get("lockstep") else \
            max(self.tick, int(fields.get("until", 0))) + int(fields.get("trace_rows", 0)) * TRACE_DIVIDER_MAX + 1
        start = time.monotonic()
        limit = start + given_up + (0.0 if furthest == UNTIL_MAX else (furthest - self.tick) * TICK_S / SLOWEST)
        heard = start  # the stage last answered (or the request was first sent)
        with self._changed:
            waits = resend_waits(self.client.resend_s, self.client.timeout)
            while True:
                if self._foreign is not None:
                    raise self._foreign
                if not sent:
                    try:
                        self.client.bus.send(frame)
                    except can.CanError:
                        pass  # as if lost: sent again
                sent = False
                self._changed.wait_for(lambda: seq in self._answers or self._bus_error or self._foreign,
                                       max(0.0, min(next(waits), heard + given_up - time.monotonic())))
                if self._foreign is not None:
                    raise self._foreign
                if self._bus_error is not None and seq not in self._answers:
                    raise notifier_failed(self._bus_error)
                answer = self._answers.pop(seq, None)
                if answer is not None and not (self.tick if not fields.get("reset") else 0) <= answer["tick"] <= furthest:
                    self._distrust(f"a SIM_CLOCK for seq {seq} at stage tick {answer['tick']}, where the simulator's "
                                   f"clock stood at {self.tick} and could run to {furthest} at most: not the simulator's")
                    raise self._foreign  # type: ignore[misc]
                if answer is not None and not answer["running"]:
                    self._given[seq] = answer["data"]
                    if len(self._given) > GIVEN_KEPT:
                        del self._given[next(iter(self._given))]
                    self.tick = answer["tick"]
                    # sent after all the stage sent before it: the reading a PING and a STATUS_REQUEST would
                    # give, without round trips of their own
                    self.client.clock_read_otherwise(self.tick, answer["heard_after"],
                                                     {axis: bool(answer["busy"] >> i & 1) for i, axis in enumerate(AXES)})
                    return answer
                now = time.monotonic()
                if answer is not None:
                    heard = now
                elif now >= heard + given_up:
                    raise StageTimeout(f"no answer from the simulated stage to SIM_CONTROL (seq {seq}) within "
                                       f"{given_up:g} s")
                if now >= limit:
                    raise StageTimeout(f"the simulated stage has not run the {(furthest - self.tick) * TICK_S:g} s of "
                                       f"stage time granted (SIM_CONTROL seq {seq}) in {now - start:.1f} s: it is "
                                       f"frozen, whatever says it still runs")
