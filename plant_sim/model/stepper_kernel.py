"""The stepper stage's hot loop (numba): every Ts, for each axis, the firmware issues the
microsteps of its trapezoidal step-rate profile (every move ending in +x: a move in -x
overshoots and comes back), and the mechanics turn the commanded microstep into where the
carriage really is. Open loop: nothing flows back.

    carriage = motor - dir * backlash(x) - lag + microstep_error(motor) + pitch_error(x)
    motor    = commanded + dir * compensation + slip
    lag      = (2/pi) asin(f) * full_step + compliance * f
    f        = dir * drag(x) + inertia * a          (the force the motor delivers, of its pull-out force)

`commanded` is the firmware's microstep count (the protocol's encoder field), `dir` the
direction of the last move (the firmware adds `compensation` steps when it reverses, its
backlash and lost-motion compensation), `lag` the rotor's load angle on the torque-angle
curve of a two-phase hybrid motor (a full step behind at pull-out) plus the drive's axial
windup under the same force. Past pull-out (|f| > 1) the rotor
stalls; once the load drops again it re-locks a whole electrical period (4 full steps) from
where the firmware thinks it is: a missed step, kept in `slip` (the firmware never knows).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drivers.protocol.vocabulary import AxisState, Fault

from .axis_record import EventKind
from .firmware.profile import evaluate, plan_move, plan_stop
from .kernel import TRACE_PER_AXIS, interpolate, reference_noise
from .params import TS
from .stepper_params import StepperParams

IDLE, MOVING, SETTLING, FAULTED, ESTOP = (int(AxisState.IDLE), int(AxisState.MOVING), int(AxisState.SETTLING),
                                          int(AxisState.FAULT), int(AxisState.ESTOP))
MOVE_DONE, FAULT_EVENT = int(EventKind.MOVE_DONE), int(EventKind.FAULT)
TRAVEL_LIMIT = int(Fault.TRAVEL_LIMIT)
REACHED, STOPPED, ABORTED = 0, 1, 2  # as firmware/control.py: the MOVE_DONE event's last column
MAP_DRAG, MAP_PITCH, MAP_BACKLASH = 0, 1, 2

STEPPER_DTYPE = np.dtype([
    # mechanics
    ("x", "f8"), ("slip", "f8"), ("slip_locked", "f8"), ("dir", "f8"), ("stalled", "i8"), ("lost_steps", "i8"),
    ("full_step", "f8"), ("ms_a1", "f8"), ("ms_a2", "f8"), ("ms_ph1", "f8"), ("ms_ph2", "f8"),
    ("pitch_a", "f8"), ("pitch_ph", "f8"), ("lead", "f8"), ("comp", "f8"), ("compliance", "f8"), ("inertia", "f8"), ("sync_period", "f8"),
    ("resolution", "f8"), ("hard_limit", "f8"),
    # firmware
    ("state", "i8"), ("faults", "i8"), ("enc", "i8"), ("target", "f8"),
    ("p_start", "f8"), ("p_dir", "f8"), ("p_v0", "f8"), ("p_vpk", "f8"),
    ("p_t1", "f8"), ("p_t2", "f8"), ("p_t3", "f8"), ("p_acc", "f8"), ("p_ticks", "i8"),
    ("yr", "f8"), ("vr", "f8"), ("ar", "f8"), ("stopped", "i8"),
    ("move_tick", "i8"), ("settle_tick", "i8"), ("settle_ticks", "i8"), ("zero", "i8"), ("ref_zero", "f8"),
    ("accel", "f8"), ("vmax", "f8"), ("overtravel", "f8"), ("approaching", "i8"),
])


def new_stepper_axes(params: StepperParams, n: int, seed: int) -> np.ndarray:
    """n axes at the centre of travel, energised, holding 0; the phases of their errors from the seed."""
    m, fw = params.mechanics, params.firmware
    axes = np.zeros(n, dtype=STEPPER_DTYPE)
    for i in range(n):
        rng = np.random.default_rng([seed, i, 0x57E9])
        rec = axes[i]
        rec["full_step"], rec["lead"] = m.full_step, m.lead
        rec["ms_a1"], rec["ms_a2"] = m.microstep_error
        rec["ms_ph1"], rec["ms_ph2"], rec["pitch_ph"] = rng.uniform(0.0, 2.0 * np.pi, 3)
        rec["pitch_a"] = m.pitch_per_turn
        rec["compliance"] = m.axial_compliance
        rec["comp"] = m.backlash + lag(m.drag_ratio, m.full_step, m.axial_compliance)  # the factory's lost-motion compensation
        rec["inertia"] = m.inertia_ratio
        rec["sync_period"] = m.lost_sync_steps * m.full_step
        rec["dir"] = 1.0
        rec["resolution"] = params.encoder.resolution
        rec["hard_limit"] = params.travel.hard_limit
        rec["state"] = IDLE
        rec["settle_ticks"] = int(round(fw.settle / TS))
        rec["accel"], rec["vmax"] = fw.accel, fw.vmax
        rec["overtravel"] = fw.approach_overtravel
    return axes


def stepper_maps(params: StepperParams, seed: int, axis: int):
    """(x0, step, [drag ratio, pitch error (m), backlash (m)]) along one axis, from (seed, axis)."""
    m = params.mechanics
    rng = np.random.default_rng([seed, axis, 0x57E9, 1])
    half = params.travel.hard_limit + 5e-3
    x = np.arange(-half, half + m.map_step, m.map_step)
    drag = m.drag_ratio * np.clip(1.0 + m.drag_variation * _correlated(rng, x.size, m.drag_correlation / m.map_step), 0.0, None)
    count = rng.poisson(m.tight_spot_density * (x[-1] - x[0]))
    for centre, height in zip(rng.uniform(x[0], x[-1], count), rng.uniform(*m.tight_spot_height, count)):
        drag += height * np.exp(-(((x - centre) / m.tight_spot_width) ** 10))  # a tight stretch: flat top, soft edges
    pitch = m.pitch_residual * _correlated(rng, x.size, m.pitch_correlation / m.map_step)
    backlash = m.backlash * (1.0 + m.backlash_variation * _correlated(rng, x.size, m.pitch_correlation / m.map_step))
    return float(x[0]), m.map_step, np.stack([drag, pitch, backlash])


def _correlated(rng, n: int, correlation_samples: float) -> np.ndarray:
    """Unit-variance Gaussian noise with a Gaussian autocorrelation of the given length (in samples)."""
    width = max(1, int(4 * correlation_samples))
    taps = np.exp(-0.5 * (np.arange(-width, width + 1) / correlation_samples) ** 2)
    white = rng.standard_normal(n + 2 * width)
    size = white.size + taps.size
    field = np.fft.irfft(np.fft.rfft(white, size) * np.fft.rfft(taps, size), size)[taps.size - 1: white.size]
    return (field - field.mean()) / field.std()


@njit(cache=True, error_model="numpy")
def lag(f, full_step, compliance):
    """How far the carriage trails the commanded microstep under force f (of the pull-out force):
    the rotor's load angle (a full step at pull-out) and the drive's axial windup."""
    f = max(-1.0, min(1.0, f))
    return 2.0 / math.pi * math.asin(f) * full_step + compliance * f


@njit(cache=True, error_model="numpy")
def emit(ev, n_ev, kind, axis, tick, a, b, c, d):
    if n_ev < ev.shape[0]:
        ev[n_ev, 0], ev[n_ev, 1], ev[n_ev, 2] = kind, axis, tick
        ev[n_ev, 3], ev[n_ev, 4], ev[n_ev, 5], ev[n_ev, 6] = a, b, c, d
    return n_ev + 1


@njit(cache=True, error_model="numpy")
def start_move(rec, target, tick):
    """A profiled move from the commanded position to `target` (taken to the nearest microstep).

    Every move ends travelling in +x (unidirectional approach): a move in -x runs `overtravel`
    past its target, then comes back to it, so the nut always ends on the same flank.
    """
    start = rec.enc * rec.resolution
    rec.target = round(target / rec.resolution) * rec.resolution
    rec.stopped = 0
    rec.move_tick = tick
    leg = rec.target
    rec.approaching = 0
    if rec.target < start and rec.overtravel > 0.0:
        leg = round((rec.target - rec.overtravel) / rec.resolution) * rec.resolution
        rec.approaching = 1
    begin_leg(rec, start, leg)
    rec.state = MOVING


@njit(cache=True, error_model="numpy")
def begin_leg(rec, start, end):
    plan_move(rec, start, end)
    evaluate(rec, 0.0)
    if end != start:
        rec.dir = 1.0 if end > start else -1.0  # reversing: the compensation steps go out first


@njit(cache=True, error_model="numpy")
def stop_move(rec):
    if rec.state == MOVING:
        plan_stop(rec)
        rec.stopped = 1
        rec.approaching = 0


@njit(cache=True, error_model="numpy")
def hold_here(rec):
    rec.yr, rec.vr, rec.ar = rec.enc * rec.resolution, 0.0, 0.0
    rec.target = rec.yr
    rec.state = IDLE


@njit(cache=True, error_model="numpy")
def firmware_step(rec, axis, tick, ev, n_ev):
    """One sample of the step generator. Returns n_ev."""
    state = rec.state
    if abs(rec.x) >= rec.hard_limit and state != FAULTED and state != ESTOP:
        in_move = state == MOVING or state == SETTLING
        rec.faults |= TRAVEL_LIMIT
        rec.state = FAULTED
        rec.vr, rec.ar = 0.0, 0.0
        n_ev = emit(ev, n_ev, FAULT_EVENT, axis, tick, rec.faults, rec.enc, 0.0, 0.0)
        if in_move:
            n_ev = emit(ev, n_ev, MOVE_DONE, axis, tick, rec.enc, tick - rec.move_tick, 0.0, ABORTED)
        return n_ev
    if state == MOVING:
        rec.p_ticks += 1
        if evaluate(rec, rec.p_ticks * TS):
            if rec.approaching == 1:  # past the target in -x: the final approach, in +x
                rec.approaching = 0
                begin_leg(rec, rec.yr, rec.target)
            else:
                if rec.stopped == 0:
                    rec.yr = rec.target
                else:
                    rec.target = round(rec.yr / rec.resolution) * rec.resolution
                rec.state = SETTLING
                rec.settle_tick = tick
        rec.enc = int(round(rec.yr / rec.resolution))  # the microsteps issued so far
    elif state == SETTLING and tick - rec.settle_tick >= rec.settle_ticks:
        rec.state = IDLE
        n_ev = emit(ev, n_ev, MOVE_DONE, axis, tick, rec.enc, tick - rec.move_tick, 0.0, rec.stopped)
    return n_ev


@njit(cache=True, error_model="numpy")
def mechanics_step(rec, fmaps, x0, inv_dx):
    """Where the carriage is after this sample's microsteps (see the module's doc)."""
    commanded = rec.enc * rec.resolution
    accel = rec.ar if rec.state == MOVING else 0.0
    f = rec.dir * interpolate(fmaps[MAP_DRAG], x0, inv_dx, rec.x) + rec.inertia * accel
    if abs(f) > 1.0:  # beyond pull-out: the rotor stalls where it is while the steps run on
        if rec.stalled == 0:
            rec.stalled = 1
            rec.slip_locked = rec.slip
        rec.slip = rec.x - commanded - rec.dir * rec.comp
        return
    if rec.stalled == 1:  # it catches the field again, a whole number of electrical periods off
        rec.stalled = 0
        periods = round((rec.slip - rec.slip_locked) / rec.sync_period)
        rec.slip = rec.slip_locked + periods * rec.sync_period
        rec.lost_steps += int(abs(periods) * round(rec.sync_period / rec.full_step))
    motor = commanded + rec.dir * rec.comp + rec.slip
    phase = 2.0 * math.pi * motor / rec.full_step
    ms = rec.ms_a1 * math.sin(phase + rec.ms_ph1) + rec.ms_a2 * math.sin(2.0 * phase + rec.ms_ph2)
    turn = rec.pitch_a * math.sin(2.0 * math.pi * motor / rec.lead + rec.pitch_ph)
    rec.x = (motor + ms + turn + interpolate(fmaps[MAP_PITCH], x0, inv_dx, commanded)
             - rec.dir * interpolate(fmaps[MAP_BACKLASH], x0, inv_dx, commanded) - lag(f, rec.full_step, rec.compliance))


@njit(cache=True, error_model="numpy")
def run_stepper_ticks(axes, tick0, n_ticks, fmaps, x0, inv_dx, ref_noise, seed, ev, trace, decimation,
                      landing_decimation, stop_on_event):
    """Run up to n_ticks samples from stage clock tick0: (ticks run, events written, trace rows written),
    as plant_sim.model.kernel.run_ticks (a row every `landing_decimation` ticks too while an axis settles)."""
    n_ev = 0
    rows = 0
    n_axes = axes.shape[0]
    for k in range(n_ticks):
        tick = tick0 + k
        log_row = decimation > 0 and tick % decimation == 0
        if decimation > 0 and not log_row and landing_decimation > 0 and tick % landing_decimation == 0:
            for i in range(n_axes):
                if axes[i].state == SETTLING:
                    log_row = True
        if log_row:
            trace[rows, 0] = tick
        before = n_ev
        for i in range(n_axes):
            rec = axes[i]
            c = 1 + i * TRACE_PER_AXIS
            if log_row:
                trace[rows, c + 2] = rec.x + ref_noise * reference_noise(seed, i, tick)
            n_ev = firmware_step(rec, i, tick, ev, n_ev)
            if log_row:
                trace[rows, c] = rec.target
                trace[rows, c + 1] = rec.yr
                trace[rows, c + 3] = rec.enc
                trace[rows, c + 4] = 0.0  # no DC drive voltage
                trace[rows, c + 5] = 0.0  # no sliding variable
                trace[rows, c + 6] = rec.state
            if rec.state == MOVING or rec.state == SETTLING:
                mechanics_step(rec, fmaps[i], x0, inv_dx)
        if log_row:
            rows += 1
        if (stop_on_event and n_ev > before) or n_ev + 2 * n_axes > ev.shape[0] or rows >= trace.shape[0]:
            return k + 1, n_ev, rows
    return n_ticks, n_ev, rows


@njit(cache=True, error_model="numpy")
def stepper_quiescent(axes):
    for i in range(axes.shape[0]):
        if axes[i].state == MOVING or axes[i].state == SETTLING:
            return False
    return True
