"""impulse: the open-loop impulse of Fig. 9 (12 V for one Ts, then 0 V), with friction as
measured, and without friction as Eq. (7) predicts from the motor's constants."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers import AxisState

from .base import PAPER, TS, Limit, Measurement, Plan, PlanContext
from .options import TRAVEL_MM, Option, OptionError
from .report import Section, Table


@dataclass(frozen=True)
class MotorConstants:
    R: float  # armature resistance, ohm
    Kt: float  # torque constant, N*m/A
    Ke: float  # back-EMF constant, V*s/rad
    J: float  # rotor inertia, kg*m^2
    r: float  # friction-wheel radius, m


# The paper's Table I (Namiki coreless motor, friction wheel): the figures Eq. (7)'s
# frictionless response is predicted from. The plan's reference, not read from the stage:
# a stage under test is checked against what the paper's stage was built from.
PAPER_TABLE_I = MotorConstants(R=11.0, Kt=12.7e-3, Ke=1.3e-3 * 60 / (2 * math.pi), J=1.1e-7, r=1.542e-3)
PULSE_V = 12.0
# "final" is where the stage came to rest: it may have moved no more than this in the record's last REST_S
REST_UM, REST_S = 0.05, 0.01
# Fig. 9: where the paper's stage ended and peaked (um)
PAPER_FIG9 = {"frictionless_final_um": 150, "friction_final_um": 6, "friction_peak_um": 12}
FIG9_ROWS = (("frictionless_final_um", "final, frictionless (Eq. 7)"),
             ("friction_final_um", "final, with friction (median of places)"),
             ("friction_peak_um", "peak, with friction (median of places)"))


def frictionless_final_m(volts: float = PULSE_V, ticks: int = 1, motor: MotorConstants = PAPER_TABLE_I) -> float:
    """Eq. (7) with b = 0: where a frictionless stage ends after `volts` for `ticks` samples."""
    accel_per_volt = motor.r * motor.Kt / (motor.J * motor.R)
    rate = motor.Ke * motor.Kt / (motor.J * motor.R)
    duration = ticks * TS
    v_end = volts * accel_per_volt / rate * (1 - math.exp(-rate * duration))
    x_end = volts * accel_per_volt / rate * duration - v_end / rate
    return x_end + v_end / rate


def still_moving(x_um: np.ndarray, rest_samples: int, record_s: float, place_m: float) -> None:
    """OptionError if the response had not come to rest by the end of the record: its last
    value would be no final figure (a record too short for this stage)."""
    tail = x_um[-rest_samples:]
    if len(tail) and float(np.ptp(tail)) > REST_UM:
        raise OptionError(f"option record_s: the stage at {place_m * 1e3:g} mm still moved {float(np.ptp(tail)):.3g} um "
                          f"in the last {REST_S * 1e3:g} ms of the {record_s:g} s record (at rest: at most {REST_UM:g} "
                          f"um): no final figure; give a longer -o record_s (default 0.15)")


class Impulse(Plan):
    """Fig. 9: the open-loop impulse (12 V for one Ts), with friction as measured and without as Eq. (7) predicts."""

    name = "impulse"
    stages = ("dc",)  # it drives OPEN_LOOP, which the stepper stage has not
    options = {"places": Option(21, int, 1, 1000, help="spots of the rod shot at; the figures are their medians"),
               "span_mm": Option(10.0, float, 0.0, TRAVEL_MM - 1.0, help="the spots spread over +-span_mm"),
               "record_s": Option(0.15, float, 0.005, 1.0, help="how long after the pulse the response is read (the stage must be at rest by "
                                                                 "its end: at most 0.05 um in its last 10 ms)")}

    def places(self, options: dict) -> np.ndarray:
        """One shot samples one spot of the rod; the figure is the median over several."""
        n = int(options["places"])
        span = float(options["span_mm"]) * 1e-3
        return np.linspace(-span, span, n) if n > 1 else np.zeros(1)

    def total_steps(self, options: dict) -> int:
        return int(options["places"])

    def run(self, ctx: PlanContext) -> dict:
        client, record = ctx.client, int(round(float(ctx.options["record_s"]) / TS))
        finals, peaks = [], []
        for place in self.places(ctx.options):
            client.move_and_wait("X", float(place))
            client.open_loop("X", 0.0, 1)  # drive off: let the bristles relax first
            rest_tick = client.ping() + int(0.2 / TS)
            start = ctx.reference.read("X", rest_tick)
            client.clear("X")
            client.set_telemetry_rate(1)
            try:
                before = client.ping()
                client.open_loop("X", PULSE_V, 1)
                after = client.ping()  # the pulse went out in between: an idle stage's clock runs on
                ctx.reference.read("X", after + 2 * record)
            finally:
                client.set_telemetry_rate(ctx.options.get("telemetry_divider", 0))
            trace = ctx.telemetry(before, after + 2 * record)
            moved = trace["X.state"] == AxisState.OPEN_LOOP  # from the pulse on
            x = (trace["X.reference"][moved][:record] - start) * 1e6
            still_moving(x, int(round(REST_S / TS)), float(ctx.options["record_s"]), float(place))
            finals.append(float(x[-1]))
            peaks.append(float(x.max()))
            client.clear("X")
            ctx.advance(1)
        return {"stage_ticks": 0, "friction_final_um": float(np.median(finals)),
                "friction_peak_um": float(np.median(peaks)), "finals_um": finals, "peaks_um": peaks,
                "frictionless_final_um": frictionless_final_m() * 1e6}

    def summarize(self, rows, extra: dict, options: dict) -> dict:
        keys = ("frictionless_final_um", "friction_final_um", "friction_peak_um", "finals_um", "peaks_um")
        return {k: extra[k] for k in keys if k in extra}

    def measurements(self, summary: dict, options: dict) -> list[Measurement]:
        # Fig. 9 identifies the plant: every limit is the paper's figure, none a spec
        return [Measurement("frictionless final (Eq. 7)", summary["frictionless_final_um"], "um", Limit(145, 155), PAPER),
                Measurement("final with friction (median)", summary["friction_final_um"], "um", Limit(4.5, 7.5), PAPER),
                Measurement("peak with friction (median)", summary["friction_peak_um"], "um", Limit(10, 14), PAPER)]

    def extra_summary(self, controllers: dict) -> dict:
        if not controllers:
            return {}
        first = next(iter(controllers.values()))
        return {k: first[k] for k, _ in FIG9_ROWS}

    def report_sections(self, summary: dict) -> list[Section]:
        rows = [[name, f"{summary.get(key, float('nan')):.2f}", str(PAPER_FIG9[key])] for key, name in FIG9_ROWS]
        return [Section("Fig. 9: open-loop impulse (12 V for one Ts)", [Table(["figure", "ours (um)", "paper (um)"], rows)])]
