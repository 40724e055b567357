"""The firmware's control law (numba): what the stage's MCU runs every Ts for one axis:
profile, controller, settle detection, fine tuning (Fig. 10), manual-push handling and
faults; and the state changes a command makes (called by commands.py once accepted).

The firmware sees only what the real one sees: the encoder count, the limit
switch and its commands; it returns the drive voltage. Positions here are raw
encoder coordinates in metres (count * resolution); set-zero is applied at the
command interface, as the real firmware would apply an offset.
"""

from __future__ import annotations

from numba import njit

from drivers.protocol.vocabulary import AxisState, Controller, Fault

from ..axis_record import EventKind
from ..params import TS
from .profile import evaluate, plan_move, plan_stop

IDLE, MOVING, SETTLING, MANUAL, FAULTED, ESTOP, OPEN_LOOP = (
    int(AxisState.IDLE), int(AxisState.MOVING), int(AxisState.SETTLING),
    int(AxisState.MANUAL), int(AxisState.FAULT), int(AxisState.ESTOP), int(AxisState.OPEN_LOOP),
)
PID, SMC, SMC_FT = int(Controller.PID), int(Controller.SMC), int(Controller.SMC_FT)
MOVE_DONE, FAULT_EVENT, PUSHED = int(EventKind.MOVE_DONE), int(EventKind.FAULT), int(EventKind.PUSHED)
TRAVEL_LIMIT, STALL, FOLLOWING = int(Fault.TRAVEL_LIMIT), int(Fault.STALL), int(Fault.FOLLOWING_ERROR)
REACHED, STOPPED, ABORTED = 0, 1, 2  # how a move ended: the MOVE_DONE event's last column


@njit(cache=True, error_model="numpy")
def emit(ev, n_ev, kind, axis, tick, a, b, c, d):
    if n_ev < ev.shape[0]:
        ev[n_ev, 0], ev[n_ev, 1], ev[n_ev, 2] = kind, axis, tick
        ev[n_ev, 3], ev[n_ev, 4], ev[n_ev, 5], ev[n_ev, 6] = a, b, c, d
    return n_ev + 1


@njit(cache=True, error_model="numpy", inline="always")
def setpoint_counts(rec):
    return round((rec.yr + rec.shift) / rec.resolution)


@njit(cache=True, error_model="numpy", inline="always")
def smc_voltage(rec, e1):
    """Eq. (4) with the boundary layer sat(sigma/d), in its discrete reading (see SmcParams).
    Returns (voltage, sigma)."""
    e2 = (e1 - rec.e_prev) / TS
    sigma = rec.p1 * e1 + rec.p2 * rec.lam * e2
    s = max(-1.0, min(1.0, sigma / rec.d))
    return (rec.ar + rec.a_emf * rec.vr + (rec.p1 / rec.p2 - rec.a_emf) * e2 + rec.mu / rec.p2 * s) / rec.b, sigma


@njit(cache=True, error_model="numpy", inline="always")
def arm_hold(rec):
    """The settled hold (SmcParams.hold_band_counts): from now on, while the encoder stays
    within the band of this count, drive the static voltage of this count (the SMC law
    without its velocity term), whatever count changes the stage makes inside the band."""
    rec.hold_enc = rec.enc
    e1 = rec.yr + rec.shift - rec.enc * rec.resolution
    s = max(-1.0, min(1.0, rec.p1 * e1 / rec.d))
    rec.hold_u = max(-rec.u_max, min(rec.u_max, (rec.ar + rec.a_emf * rec.vr + rec.mu / rec.p2 * s) / rec.b))


@njit(cache=True, error_model="numpy", inline="always")
def in_hold(rec):
    """An SMC axis whose move is done, inside the band of its settled hold."""
    return (rec.hold_band > 0.0 and rec.state == IDLE and rec.ctrl != PID
            and abs(rec.enc - rec.hold_enc) <= rec.hold_band)


@njit(cache=True, error_model="numpy", inline="always")
def rearms_hold(rec):
    """Out of its hold's band, an SMC axis still again for the settle time holds again."""
    return (rec.hold_band > 0.0 and rec.state == IDLE and rec.ctrl != PID
            and abs(rec.enc - rec.hold_enc) > rec.hold_band and rec.still >= rec.settle_ticks)


@njit(cache=True, error_model="numpy", inline="always")
def pid_voltage(rec, e1):
    """The original firmware's PID, error in um: PD while moving; the integral trims
    only once the axis has come to rest after its profile, only inside the integral
    window (integral separation) and not within one count of the setpoint.
    Returns (voltage, the integral)."""
    e_um = e1 * 1e6
    integ = rec.integ
    if (rec.state != MOVING and rec.still >= rec.i_after_still and abs(e1) <= rec.iwin
            and abs(e1) > rec.i_dead_band * rec.resolution):  # no hunting at rest
        integ += e_um
        limit = rec.u_max / rec.ki
        integ = max(-limit, min(limit, integ))
    return rec.kp * e_um + rec.ki * integ + rec.kd * (e_um - rec.e_prev * 1e6), integ


@njit(cache=True, error_model="numpy")
def start_move(rec, target, tick):
    """Begin a profiled move from where the encoder is now (the caller has checked travel).

    The target is taken to the nearest encoder count: the firmware knows only counts.
    """
    start = rec.enc * rec.resolution
    rec.target = round(target / rec.resolution) * rec.resolution
    rec.shift = 0.0
    rec.integ = 0.0
    rec.ft_loops = 0
    rec.stopped = 0
    rec.move_tick = tick
    plan_move(rec, start, target)
    evaluate(rec, 0.0)
    rec.e_prev = rec.yr - start
    rec.state = MOVING


@njit(cache=True, error_model="numpy")
def start_move_of(axes, i, target, tick):
    """start_move on axis i: called from Python, numba takes the array far quicker than one record of it."""
    start_move(axes[i], target, tick)


@njit(cache=True, error_model="numpy")
def stop_move(rec):
    if rec.state == MOVING:
        plan_stop(rec)
        rec.stopped = 1


@njit(cache=True, error_model="numpy")
def drive_off(rec, state):
    rec.state = state
    rec.u = 0.0


@njit(cache=True, error_model="numpy")
def fault(rec, axis, tick, bit, ev, n_ev):
    """Drive off with fault `bit`. A move under way ends with it: its MOVE_DONE follows
    the FAULT event, marked aborted, so a host waiting on the move hears of its end."""
    in_move = rec.state == MOVING or rec.state == SETTLING
    rec.faults |= bit
    drive_off(rec, FAULTED)
    n_ev = emit(ev, n_ev, FAULT_EVENT, axis, tick, rec.faults, rec.enc, 0.0, 0.0)
    if in_move:
        n_ev = emit(ev, n_ev, MOVE_DONE, axis, tick, rec.enc, tick - rec.move_tick, rec.ft_loops, ABORTED)
    return n_ev


@njit(cache=True, error_model="numpy")
def hold_here(rec):
    """Make the current encoder position the setpoint and hold it (after a clear or a push)."""
    here = rec.enc * rec.resolution
    rec.yr, rec.vr, rec.ar = here, 0.0, 0.0
    rec.target = here
    rec.shift = 0.0
    rec.integ = 0.0
    rec.e_prev = 0.0
    rec.hold_error = 0
    rec.still = 0
    rec.state = IDLE
    arm_hold(rec)


@njit(cache=True, error_model="numpy", inline="always")
def in_position(rec):
    """The encoder within the PID's in-position tolerance of the target."""
    return abs(round(rec.target / rec.resolution) - rec.enc) <= rec.inpos_counts


@njit(cache=True, error_model="numpy", inline="always")
def settle_time(rec):
    """How long the encoder must stay still to count as settled: longer after a fine-tune shift."""
    return rec.settle_ticks if rec.ft_loops == 0 else rec.ft_settle_ticks


@njit(cache=True, error_model="numpy", inline="always")
def settled(rec, tick):
    """When a move counts as done. SMC: still for the settle time (longer after a
    fine-tune shift). The original PID firmware: in position (within the tolerance) for
    its in-position time, or, failing that, still when its settle timeout runs out."""
    if rec.ctrl == PID:
        return rec.in_position >= rec.inpos_ticks or (
            tick - rec.settle_tick >= rec.pid_settle_timeout and rec.still >= rec.settle_ticks)
    return rec.still >= settle_time(rec)


@njit(cache=True, error_model="numpy", inline="always")
def drive_open_loop(rec):
    """OPEN_LOOP: the commanded voltage for its ticks, then 0 V; no feedback."""
    rec.u = rec.ol_volts if rec.ol_ticks > 0 else 0.0
    rec.ol_ticks -= 1


@njit(cache=True, error_model="numpy", inline="always")
def count_stillness(rec):
    """rec.still: samples the encoder has stayed within still_counts of where it came to rest."""
    if abs(rec.enc - rec.still_at) > rec.still_counts:
        rec.still_at = rec.enc
        rec.still = 0
    else:
        rec.still += 1


@njit(cache=True, error_model="numpy", inline="always")
def wait_for_the_hand(rec, axis, tick, ev, n_ev):
    """MANUAL: drive off while pushed; once still, hold where the hand left the axis."""
    rec.u = 0.0
    if rec.still >= settle_time(rec):
        hold_here(rec)
        n_ev = emit(ev, n_ev, PUSHED, axis, tick, rec.enc, 0.0, 0.0, 0.0)
    return n_ev


@njit(cache=True, error_model="numpy", inline="always")
def pushed_away(rec):
    """IDLE: moved off its setpoint by more than it had settled off, plus the push threshold."""
    return abs(setpoint_counts(rec) - rec.enc) > rec.hold_error + rec.push_counts


@njit(cache=True, error_model="numpy", inline="always")
def follow_profile(rec, tick):
    """MOVING: the next profile sample; at its end, to SETTLING (at the target, or where a stop ended)."""
    rec.p_ticks += 1
    if evaluate(rec, rec.p_ticks * TS):
        if rec.stopped == 0:
            rec.yr = rec.target
        else:
            rec.target = rec.yr
        rec.state = SETTLING
        rec.settle_tick = tick
        rec.still = 0
        rec.in_position = 0


@njit(cache=True, error_model="numpy", inline="always")
def settle(rec, axis, tick, ev, n_ev):
    """SETTLING: once settled, fine-tune (Fig. 10) or report the move done; a stall fault
    when it does not settle in time (then the axis is FAULTED)."""
    error_counts = round(rec.target / rec.resolution) - rec.enc
    rec.in_position = rec.in_position + 1 if in_position(rec) else 0
    if settled(rec, tick):
        if (rec.ctrl == SMC_FT and rec.stopped == 0 and abs(error_counts) > rec.ft_counts
                and rec.ft_loops < rec.ft_max):
            # Fig. 10: y_r* = y_r - e, i.e. shift the setpoint by the remaining error
            rec.shift += rec.target - rec.enc * rec.resolution
            rec.ft_loops += 1
            rec.still = 0
        else:
            rec.state = IDLE
            rec.hold_error = abs(setpoint_counts(rec) - rec.enc)
            arm_hold(rec)
            n_ev = emit(ev, n_ev, MOVE_DONE, axis, tick, rec.enc, tick - rec.move_tick,
                        rec.ft_loops, rec.stopped)
    elif tick - rec.settle_tick > rec.timeout_ticks:
        n_ev = fault(rec, axis, tick, STALL, ev, n_ev)
    return n_ev


@njit(cache=True, error_model="numpy", inline="always")
def control_law(rec, axis, tick, ev, n_ev):
    """The drive voltage from the error to the setpoint (PID or SMC), clamped to the supply;
    a following-error fault when a busy axis is too far off."""
    e1 = rec.yr + rec.shift - rec.enc * rec.resolution
    if rec.state != IDLE and abs(e1) > rec.follow_limit:
        return fault(rec, axis, tick, FOLLOWING, ev, n_ev)
    if rearms_hold(rec):
        arm_hold(rec)
    if in_hold(rec):
        u, rec.sigma = rec.hold_u, rec.p1 * e1
    elif rec.ctrl == PID:
        u, rec.integ = pid_voltage(rec, e1)
        rec.sigma = 0.0
    else:
        u, rec.sigma = smc_voltage(rec, e1)
    rec.e_prev = e1
    rec.u = max(-rec.u_max, min(rec.u_max, u))
    return n_ev


@njit(cache=True, error_model="numpy", inline="always")
def holds(rec):
    """True when the next control period would change nothing but the stillness and
    in-position counts (IDLE, SETTLING) or the spent open-loop ticks: the axis holds still
    with the voltage the control law gives it already, or its drive is off. (The caller
    checks that the physics is at rest, the encoder unchanged and the limit switch clear,
    and passes at most held_ticks() periods.)"""
    state = rec.state
    if state == FAULTED or state == ESTOP or state == OPEN_LOOP:
        return rec.u == 0.0 and (state != OPEN_LOOP or rec.ol_ticks <= 0)
    if state != IDLE and state != SETTLING:
        return False
    if abs(rec.enc - rec.still_at) > rec.still_counts or (state == IDLE and pushed_away(rec)):
        return False
    e1 = rec.yr + rec.shift - rec.enc * rec.resolution
    if e1 != rec.e_prev or rearms_hold(rec):
        return False
    if in_hold(rec):
        return rec.p1 * e1 == rec.sigma and rec.hold_u == rec.u
    if rec.ctrl == PID:
        if rec.still < rec.i_after_still:
            return False  # its integral may start trimming
        u, integ = pid_voltage(rec, e1)
        sigma = 0.0
        if integ != rec.integ:
            return False
    else:
        u, sigma = smc_voltage(rec, e1)
    return sigma == rec.sigma and max(-rec.u_max, min(rec.u_max, u)) == rec.u


NEVER = 1 << 62  # no period of a holding IDLE, FAULT or OPEN_LOOP axis changes more than its counts


@njit(cache=True, error_model="numpy", inline="always")
def held_ticks(rec, tick):
    """How many periods from `tick` an axis that holds() may be passed over: all (NEVER) but
    while SETTLING, where the period that settles it or finds it stalled must run, and for an
    SMC axis idle outside its settled hold's band, where the one that arms the hold again must."""
    if rec.state == IDLE:
        if rec.hold_band > 0.0 and rec.ctrl != PID and abs(rec.enc - rec.hold_enc) > rec.hold_band:
            return max(rec.settle_ticks - 1 - rec.still, 0)  # rearms_hold() once still reaches settle_ticks
        return NEVER
    if rec.state != SETTLING:
        return NEVER
    n = rec.timeout_ticks - (tick - rec.settle_tick) + 1  # the last with tick - settle_tick <= timeout
    if rec.ctrl == PID:
        by_time = rec.settle_tick + rec.pid_settle_timeout - tick  # periods before its timeout counts
        n = min(n, max(by_time, rec.settle_ticks - 1 - rec.still))
        if in_position(rec):
            n = min(n, rec.inpos_ticks - 1 - rec.in_position)
    else:
        n = min(n, settle_time(rec) - 1 - rec.still)
    return max(n, 0)


@njit(cache=True, error_model="numpy", inline="always")
def pass_held_ticks(rec, n):
    """What n periods do to an axis that holds(): count them."""
    if rec.state == IDLE:
        rec.still += n
    elif rec.state == SETTLING:
        rec.still += n
        if in_position(rec):
            rec.in_position += n
    elif rec.state == OPEN_LOOP:
        rec.ol_ticks -= n


@njit(cache=True, error_model="numpy", inline="always")
def firmware_step(rec, axis, tick, limit_switch, ev, n_ev):
    """One control period. The encoder has been sampled into rec.enc. Returns n_ev."""
    rec.enc_prev = rec.enc
    state = rec.state
    if limit_switch and state != FAULTED and state != ESTOP:
        return fault(rec, axis, tick, TRAVEL_LIMIT, ev, n_ev)
    if state == FAULTED or state == ESTOP:
        rec.u = 0.0
        return n_ev
    if state == OPEN_LOOP:
        drive_open_loop(rec)
        return n_ev
    count_stillness(rec)
    if state == MANUAL:
        return wait_for_the_hand(rec, axis, tick, ev, n_ev)
    if state == IDLE and pushed_away(rec):
        drive_off(rec, MANUAL)
        rec.still = 0
        return n_ev
    if state == MOVING:
        follow_profile(rec, tick)
    elif state == SETTLING:
        n_ev = settle(rec, axis, tick, ev, n_ev)
        if rec.state == FAULTED:
            return n_ev
    return control_law(rec, axis, tick, ev, n_ev)


@njit(cache=True, error_model="numpy")
def open_loop(rec, volts, ticks):
    """Drive test (Fig. 9): `volts` for `ticks` samples, then 0 V, no feedback, until cleared."""
    rec.ol_volts = volts
    rec.ol_ticks = ticks
    rec.state = OPEN_LOOP


@njit(cache=True, error_model="numpy")
def estop(rec):
    drive_off(rec, ESTOP)
    rec.stopped = 1


@njit(cache=True, error_model="numpy")
def clear(rec):
    """Leave FAULT/ESTOP: faults cleared, hold where the axis is."""
    rec.faults = 0
    hold_here(rec)
