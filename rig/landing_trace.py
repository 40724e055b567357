"""Telemetry at every stage tick around some landings, a light overview elsewhere.

The plans drive the stage through ctx.client and score it through ctx.reference; the
runner hands them this wrapper and its `reference()` instead. A *step* starts with the
first move() after the previous step's moves were waited for (fig11 moves X and Y
together: one step); it is scored once the reference sensor has read every axis it
moved. For the first scored step and every `every`-th after it, the telemetry rate goes
to one frame per tick as soon as the stage has taken its first move and back once it is
scored, so the recording holds the move, the landing, each fine-tuning shift and the dwell up to the score
at 9.8 kHz of stage time. The rest runs at the plan's rate (the runner's
`telemetry_divider`, 20 Hz, unless the plan set its own).

A traced landing is 10-20 thousand frames (the simulator's clock runs on while the host
answers), about 0.2 s of CPU for the pty, the decoder and the recording: every landing
traced made a 1000-target fig11 run 26x slower, so by default (test_plans/options.py)
the first landing and every 100th after it are traced (`-o landing_trace=N`; 1 every
landing, 0 none). benchmarks/rerun_logging.py measures it.
"""

from __future__ import annotations

FULL_RATE = 1


class LandingTrace:
    def __init__(self, client, every: int, divider: int):
        self.client = client
        self.every = max(0, int(every))
        self.plan_rate = int(divider)  # the rate the plan wants outside traced landings
        self.rate = int(divider)  # the rate the stage was last set to
        self.scored_steps = 0  # steps whose every axis the reference has read since
        self._waiting: set[str] = set()  # axes moved in this step and not waited for yet
        self._unscored: set[str] = set()  # axes moved in this step and not read by the reference yet

    def __getattr__(self, name):  # everything else is the client's
        return getattr(self.client, name)

    def _set_rate(self, divider: int) -> None:
        if divider != self.rate:
            self.client.set_telemetry_rate(divider)
            self.rate = divider

    def set_telemetry_rate(self, divider_ticks: int) -> None:
        self.plan_rate = int(divider_ticks)
        self.client.set_telemetry_rate(divider_ticks)
        self.rate = int(divider_ticks)

    def move(self, axis: str, target_m: float) -> int:
        new_step = not self._waiting
        if new_step:
            self._unscored = set()
        self._waiting.add(axis)
        self._unscored.add(axis)
        seq = self.client.move(axis, target_m)
        if new_step:  # traced until the first landing is scored, then every Nth
            traced = self.every > 0 and self.scored_steps % self.every == 0
            # Raised once the stage has taken the move: while it idles before a command the
            # simulator runs its clock ahead, and every tick of that would be a frame.
            self._set_rate(FULL_RATE if traced and self.plan_rate != 0 else self.plan_rate)
        return seq

    def wait_done(self, axis: str, timeout_s: float = 30.0):
        try:
            return self.client.wait_done(axis, timeout_s)
        finally:
            self._waiting.discard(axis)

    def move_and_wait(self, axis: str, target_m: float, timeout_s: float = 30.0):
        self.move(axis, target_m)
        return self.wait_done(axis, timeout_s)

    def reference(self, sensor) -> _ScoredReference:
        """The plan's reference sensor, telling this trace when a landing has been scored."""
        return _ScoredReference(self, sensor)

    def _scored(self, axis: str) -> None:
        if axis in self._unscored:
            self._unscored.discard(axis)
            if not self._unscored:  # the step is scored: back to the overview rate
                self.scored_steps += 1
                self._set_rate(self.plan_rate)


class _ScoredReference:
    def __init__(self, trace: LandingTrace, sensor):
        self.trace, self.sensor = trace, sensor

    def read(self, axis: str, at_tick: int) -> float:
        value = self.sensor.read(axis, at_tick)
        self.trace._scored(axis)
        return value
