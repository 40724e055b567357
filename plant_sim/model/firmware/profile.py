"""The motion profile of Fig. 7: trapezoid, or triangle when the move is too short
to reach top speed; also the deceleration ramp of a stop.

A profile is: start position, direction, initial speed v0, peak speed, and the
durations t1 (v0 -> peak), t2 (cruise), t3 (peak -> 0) at constant acceleration.
It is evaluated in closed form at every sample, so no error accumulates.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def plan_move(rec, start, target):
    """A profile from rest at `start` to rest at `target` with the axis' accel and vmax."""
    dist = target - start
    acc, vmax = rec.accel, rec.vmax
    rec.p_start = start
    rec.p_dir = 1.0 if dist >= 0.0 else -1.0
    rec.p_v0 = 0.0
    rec.p_acc = acc
    dist = abs(dist)
    if dist >= vmax * vmax / acc:
        rec.p_vpk = vmax
        rec.p_t2 = (dist - vmax * vmax / acc) / vmax
    else:
        rec.p_vpk = math.sqrt(dist * acc)
        rec.p_t2 = 0.0
    rec.p_t1 = rec.p_vpk / acc
    rec.p_t3 = rec.p_t1
    rec.p_ticks = 0


@njit(cache=True, error_model="numpy")
def plan_stop(rec):
    """Replace the running profile by a ramp from the current reference speed to rest."""
    speed = abs(rec.vr)
    rec.p_start = rec.yr
    rec.p_dir = 1.0 if rec.vr >= 0.0 else -1.0
    rec.p_v0 = speed
    rec.p_vpk = speed
    rec.p_t1 = 0.0
    rec.p_t2 = 0.0
    rec.p_t3 = speed / rec.p_acc
    rec.p_ticks = 0


@njit(cache=True, error_model="numpy")
def profile_end(rec):
    v0, vp, acc = rec.p_v0, rec.p_vpk, rec.p_acc
    d1 = v0 * rec.p_t1 + 0.5 * acc * rec.p_t1 * rec.p_t1
    return rec.p_start + rec.p_dir * (d1 + vp * rec.p_t2 + 0.5 * vp * rec.p_t3)


@njit(cache=True, error_model="numpy")
def evaluate(rec, t):
    """Set rec.yr, rec.vr, rec.ar at time t since the profile started; True once finished."""
    v0, vp, acc, s = rec.p_v0, rec.p_vpk, rec.p_acc, rec.p_dir
    t1, t2, t3 = rec.p_t1, rec.p_t2, rec.p_t3
    d1 = v0 * t1 + 0.5 * acc * t1 * t1
    if t < t1:
        pos, vel, a = v0 * t + 0.5 * acc * t * t, v0 + acc * t, acc
    elif t < t1 + t2:
        pos, vel, a = d1 + vp * (t - t1), vp, 0.0
    elif t < t1 + t2 + t3:
        tau = t - t1 - t2
        pos, vel, a = d1 + vp * t2 + vp * tau - 0.5 * acc * tau * tau, vp - acc * tau, -acc
    else:
        rec.yr, rec.vr, rec.ar = profile_end(rec), 0.0, 0.0
        return True
    rec.yr, rec.vr, rec.ar = rec.p_start + s * pos, s * vel, s * a
    return False
