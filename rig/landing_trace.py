"""Telemetry at every stage tick around the landings, a light overview elsewhere.

The firmware times it: TELEMETRY_RATE's landing divider makes it send a frame every
tick while an axis lands (from the end of its profile to its MOVE_DONE: the settling
and each fine-tuning shift), and the plan's overview rate (the runner's
`telemetry_divider`, 20 Hz, unless the plan set its own) the rest of the time. The
frames of the overview still come at the same ticks, so a plan that scores at rest
(fig11 and random: the reference 0.5 s after the move) scores the same with or without
the landings. A plan that reads sooner after a MOVE_DONE than one overview period
(tile-scan: its 5 ms exposure) gets the first frame at or after its tick, and a landing
trace can put one nearer: its rows can differ between landing_trace settings (never
between runs with the same settings).

`every` (`-o landing_trace=N`, test_plans/options.py): 1 traces every landing (the
default); N the first scored step and every Nth after it; 0 none. The plans drive the
stage through ctx.client and score it through ctx.reference; the runner hands them this
wrapper and its `reference()` instead. A *step* starts with the first move() after the
previous step's moves were waited for (fig11 moves X and Y together: one step); it is
scored once the reference sensor has read every axis it moved. benchmarks/rerun_logging.py
measures what the landings cost. The wrapper also tells the client's check_move the tick the
reference read each axis at since its move, so that a clock reading that came since covers
the check without a round trip of its own (drivers.StageClient.check_move).
"""

from __future__ import annotations

FULL_RATE = 1


class LandingTrace:
    def __init__(self, client, every: int, divider: int):
        self.client = client
        self.every = max(0, int(every))
        self.plan_rate = int(divider)  # the overview rate the plan wants
        self.landing = FULL_RATE if self.every else 0  # the landing divider the stage was last set to
        self.scored_steps = 0  # steps whose every axis the reference has read since
        self._waiting: set[str] = set()  # axes moved in this step and not waited for yet
        self._unscored: set[str] = set()  # axes moved in this step and not read by the reference yet
        self._read_at: dict[str, int] = {}  # axis -> the stage tick the reference last read it at, since its move
        self.client.set_telemetry_rate(self.plan_rate, self.landing)

    def __getattr__(self, name):  # everything else is the client's
        return getattr(self.client, name)

    def set_telemetry_rate(self, divider_ticks: int, landing_ticks: int | None = None) -> None:
        """A plan's own overview rate; the landings stay traced as this trace decides."""
        self.plan_rate = int(divider_ticks)
        self.client.set_telemetry_rate(self.plan_rate, self.landing)

    def move(self, axis: str, target_m: float) -> int:
        return self.move_together({axis: target_m})[axis]

    def move_together(self, targets: dict[str, float], then_wait_s: float | None = None) -> dict[str, int]:
        if not self._waiting:  # a new step: traced if it is the first landing or an Nth
            self._unscored = set()
            traced = self.every > 0 and self.scored_steps % self.every == 0
            landing = FULL_RATE if traced else 0
            if landing != self.landing:  # before the move: the firmware traces from its profile's end
                self.client.set_telemetry_rate(self.plan_rate, landing)
                self.landing = landing
        self._waiting.update(targets)
        self._unscored.update(targets)
        for axis in targets:
            self._read_at.pop(axis, None)
        return self.client.move_together(targets, then_wait_s=then_wait_s)

    def wait_done(self, axis: str, timeout_s: float = 30.0):
        return self.wait_together([axis], timeout_s)[axis]

    def wait_together(self, axes, timeout_s: float = 30.0) -> dict:
        try:
            return self.client.wait_together(axes, timeout_s)
        finally:
            self._waiting.difference_update(axes)

    def check_move(self, axis: str) -> None:
        """The client's, told the tick the reference read the axis at since its move."""
        self.client.check_move(axis, read_at=self._read_at.get(axis))

    def move_and_wait(self, axis: str, target_m: float, timeout_s: float = 30.0):
        self.move(axis, target_m)
        return self.wait_done(axis, timeout_s)

    def reference(self, sensor) -> _ScoredReference:
        """The plan's reference sensor, telling this trace when a landing has been scored."""
        return _ScoredReference(self, sensor)

    def _scored(self, axis: str, at_tick: int) -> None:
        self._read_at[axis] = max(int(at_tick), self._read_at.get(axis, int(at_tick)))
        if axis in self._unscored:
            self._unscored.discard(axis)
            if not self._unscored:
                self.scored_steps += 1


class _ScoredReference:
    def __init__(self, trace: LandingTrace, sensor):
        self.trace, self.sensor = trace, sensor

    def read(self, axis: str, at_tick: int) -> float:
        value = self.sensor.read(axis, at_tick)
        self.trace._scored(axis, at_tick)
        return value
