"""The stage's hot loop: every Ts, for each axis, sample the sensors, run the
firmware, then integrate the physics over the sample. Compiled with numba.

One call runs many samples and returns when asked to (events, a full trace
buffer or the tick budget), so Python only sees the stage between batches.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .firmware.control import (
    ESTOP, FAULTED, MANUAL, MOVING, NEVER, OPEN_LOOP, SETTLING, firmware_step, held_ticks, holds, pass_held_ticks,
)
from .physics import at_rest, physics_step, physics_step_pair

TRACE_FIELDS = ("target", "profile", "reference", "encoder", "voltage", "sigma", "state")
TRACE_PER_AXIS = len(TRACE_FIELDS)

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_TO_UNIT = 1.0 / 18446744073709551616.0


@njit(cache=True, error_model="numpy", inline="always")
def _splitmix(k):
    k = k + _M1
    k = (k ^ (k >> _S30)) * _M2
    k = (k ^ (k >> _S27)) * _M3
    return k ^ (k >> _S31)


@njit(cache=True, error_model="numpy")
def reference_noise(seed, axis, tick):
    """A standard normal deviate that depends only on (seed, axis, tick)."""
    k = _splitmix(np.uint64(seed) * np.uint64(1000003) + np.uint64(axis))
    k = _splitmix(k ^ np.uint64(tick))
    u1 = (float(k >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
    u2 = float(_splitmix(k)) * _TO_UNIT
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, error_model="numpy", inline="always")
def interpolate(fmap, x0, inv_dx, x):
    s = (x - x0) * inv_dx
    n = fmap.shape[0]
    if s <= 0.0:
        return fmap[0]
    if s >= n - 1:
        return fmap[n - 1]
    i = int(s)
    w = s - i
    return fmap[i] * (1.0 - w) + fmap[i + 1] * w


@njit(cache=True, error_model="numpy", inline="always")
def all_hold(axes, tick):
    """How many samples from `tick` are alike (0: this one must run): every axis at rest,
    unpushed, its encoder and limit switch as they were, and its firmware about to change
    nothing but counters, until one of them settles or stalls."""
    n = NEVER
    for i in range(axes.shape[0]):
        rec = axes[i]
        if rec.resting != 1 or rec.push_ticks != 0 or not at_rest(rec, rec.u) \
                or int(math.floor(rec.x / rec.resolution + 0.5)) != rec.enc or rec.enc_prev != rec.enc \
                or (abs(rec.x) >= rec.hard_limit and rec.state != FAULTED and rec.state != ESTOP) \
                or not holds(rec):
            return 0
        n = min(n, held_ticks(rec, tick))
    return n


@njit(cache=True, error_model="numpy", inline="always")
def _physics(axes, i, fmaps, x0, inv_dx):
    rec = axes[i]
    physics_step(rec, rec.u, interpolate(fmaps[i, 0], x0, inv_dx, rec.x), interpolate(fmaps[i, 1], x0, inv_dx, rec.x),
                 interpolate(fmaps[i, 2], x0, inv_dx, rec.x))


@njit(cache=True, error_model="numpy")
def run_ticks(axes, tick0, n_ticks, fmaps, x0, inv_dx, ref_noise, seed,
              ev, trace, decimation, landing_decimation, stop_on_event):
    """Run up to n_ticks samples from stage clock tick0.

    A trace row every `decimation` ticks (0: none), and while an axis lands (SETTLING:
    from the end of its profile to its MOVE_DONE) every `landing_decimation` ticks too.
    Returns (ticks run, events written, trace rows written). Stops early after a
    sample that emitted an event (if stop_on_event) or when a buffer is full.
    Samples where every axis holds (all_hold) are passed over up to the next traced one,
    with the same result as running them.
    """
    n_ev = 0
    rows = 0
    n_axes = axes.shape[0]
    k = 0
    while k < n_ticks:
        tick = tick0 + k
        skip = min(all_hold(axes, tick), n_ticks - k)
        if skip > 0:
            if decimation > 0:
                skip = min(skip, (decimation - tick % decimation) % decimation)
                if landing_decimation > 0:
                    for i in range(n_axes):
                        if axes[i].state == SETTLING:
                            skip = min(skip, (landing_decimation - tick % landing_decimation) % landing_decimation)
            if skip > 0:
                for i in range(n_axes):
                    pass_held_ticks(axes[i], skip)
                k += skip
                continue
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
            rec.enc = int(math.floor(rec.x / rec.resolution + 0.5))
            if log_row:
                trace[rows, c + 2] = rec.x + ref_noise * reference_noise(seed, i, tick)
            n_ev = firmware_step(rec, i, tick, abs(rec.x) >= rec.hard_limit, ev, n_ev)
            if log_row:
                trace[rows, c] = rec.target
                trace[rows, c + 1] = rec.yr + rec.shift
                trace[rows, c + 3] = rec.enc
                trace[rows, c + 4] = rec.u
                trace[rows, c + 5] = rec.sigma
                trace[rows, c + 6] = rec.state
        for i in range(0, n_axes, 2):  # each axis' physics reads only its own record: two at once
            j = i + 1
            moves_i = not at_rest(axes[i], axes[i].u)
            moves_j = j < n_axes and not at_rest(axes[j], axes[j].u)
            if moves_i and moves_j:
                a, b = axes[i], axes[j]
                physics_step_pair(a, a.u, interpolate(fmaps[i, 0], x0, inv_dx, a.x), interpolate(fmaps[i, 1], x0, inv_dx, a.x),
                                  interpolate(fmaps[i, 2], x0, inv_dx, a.x),
                                  b, b.u, interpolate(fmaps[j, 0], x0, inv_dx, b.x), interpolate(fmaps[j, 1], x0, inv_dx, b.x),
                                  interpolate(fmaps[j, 2], x0, inv_dx, b.x))
            elif moves_i:
                _physics(axes, i, fmaps, x0, inv_dx)
            elif moves_j:
                _physics(axes, j, fmaps, x0, inv_dx)
        for i in range(n_axes):
            rec = axes[i]
            if rec.push_ticks > 0:
                rec.push_ticks -= 1
                if rec.push_ticks == 0:
                    rec.f_ext = 0.0
        if log_row:
            rows += 1
        k += 1
        if (stop_on_event and n_ev > before) or n_ev + 2 * n_axes > ev.shape[0] \
                or rows >= trace.shape[0]:
            return k, n_ev, rows
    return n_ticks, n_ev, rows


@njit(cache=True, error_model="numpy")
def quiescent(axes):
    """True when no axis is busy (moving, settling, pushed, driven open loop) and all
    are at rest: then time passes with nothing changing but the clock and sensor noise."""
    for i in range(axes.shape[0]):
        rec = axes[i]
        if rec.resting != 1 or rec.push_ticks != 0 or rec.state in (MOVING, SETTLING, MANUAL) \
                or (rec.state == OPEN_LOOP and rec.ol_ticks > 0):
            return False
    return True
