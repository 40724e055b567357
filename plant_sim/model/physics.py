"""Plant physics of one axis: DC motor + wheel (Section III) with LuGre friction (Eq. 12-14).

    x' = v
    v' = b*u - a*v - (F - f_rod(x) - f_ext)/m   b = r*Kt/(J*R), a = Ke*Kt/(J*R), m = J/r^2
    z' = v - sigma0*|v|/g(v)*z              g(v) = Fc(x) + (Fs(x) - Fc(x))*exp(-|v/vs|)
    F  = sigma0*z + sigma1*z' + sigma2*v         (sigma1_speed vd = 0, the default)
    F  = sigma0*z + (sigma1*exp(-(v/vd)^2) + sigma2)*v   (vd > 0: damped in presliding, where z' ~ v)
    |z| <= g(v)/sigma0 after each sub-step with bristle_slip (off by default)

f_rod(x) is the washboard, the tangential force of the rod's waviness under the wheel's
preload (friction_map; none by default, nor in a frictionless stage). Integrated with
classical RK4, `substeps` per sample (more when the stage moves so fast that the
bristle equation gets stiff), the voltage held over the sample
(zero-order hold of the PWM drive). An axis that has come to rest under a
constant voltage and force is at an exact equilibrium of these equations, so the
integration is skipped until the voltage or the force changes.
"""

from __future__ import annotations

import math

from numba import njit

from .params import TS

REST_SPEED = 1e-9  # m/s: below this, and with no net acceleration, the axis is at rest
REST_ACCEL = 1e-6  # m/s^2
# An axis on its bristles rings down to its equilibrium on their spring (omega^2 = sigma0/m,
# ~1860 rad/s, e-folding in ~80 samples). Once the linear estimate of what is left of that creep
# (_creep_left) is below StageParams.rest_creep (0.1 nm), with no count boundary within
# CREEP_MARGIN times it, it is at rest too: the rest of the creep is dropped (it would take as
# long again to ring down to REST_SPEED). What was left, integrated on: up to 6x the estimate,
# under 0.5 nm (docs/plant-model.md; tests/test_kernel.py integrates on).
CREEP_MARGIN = 10.0
# |v|/vs past which the Stribeck excess is left out: exp(-20) = 2e-9 of it, far below the
# rod's own roughness, and the cruise (24 mm/s = 24 vs) then needs no exp at all
STRIBECK_CUTOFF = 20.0
MAX_SUBSTEPS = 256


@njit(cache=True, error_model="numpy", inline="always")
def constants(rec):
    """What the equations read of an axis' record, read once a sample: the integration then
    works on plain numbers, the same arithmetic in the same order (results bit for bit)."""
    return (rec.friction_on, rec.inv_vs, rec.sigma0, rec.sigma1, rec.sigma1_speed, rec.sigma2, rec.b, rec.a_emf,
            rec.f_ext, rec.inv_mass, rec.bristle_slip)


@njit(cache=True, error_model="numpy", inline="always")
def _level(c, v, fc, fs_excess):
    """LuGre's g(v): the friction level at speed v, from stiction down to Coulomb."""
    q = abs(v) * c[1]
    return fc + fs_excess * math.exp(-q) if q < STRIBECK_CUTOFF else fc


@njit(cache=True, error_model="numpy", inline="always")
def _derivatives(c, x, v, z, u, fc, fs_excess, f_rod):
    friction_on, _, sigma0, sigma1, sigma1_speed, sigma2, b, a_emf, f_ext, inv_mass, _ = c
    if friction_on == 0:
        return v, b * u - a_emf * v + f_ext * inv_mass, 0.0
    g = _level(c, v, fc, fs_excess)
    zdot = v - sigma0 * abs(v) / g * z
    if sigma1_speed > 0.0:  # damped in presliding (where z' ~ v), little once sliding
        force = sigma0 * z + (sigma1 * math.exp(-((v / sigma1_speed) ** 2)) + sigma2) * v
    else:
        force = sigma0 * z + sigma1 * zdot + sigma2 * v
    return v, b * u - a_emf * v - (force - f_rod - f_ext) * inv_mass, zdot


@njit(cache=True, error_model="numpy", inline="always")
def at_rest(rec, u):
    """At an equilibrium that voltage u and the present force leave unchanged."""
    return rec.resting == 1 and u == rec.u_rest and rec.f_ext == rec.f_rest


@njit(cache=True, error_model="numpy", inline="always")
def _substeps(rec, v, fc):
    """RK4 sub-steps for this sample: `substeps`, more when the bristle equation stiffens
    with speed (rate sigma0*|v|/g), to keep RK4 well inside its stability region when the
    stage is pushed fast, e.g. by hand."""
    n = rec.substeps
    if rec.friction_on == 1:
        stiff = rec.stiff_substeps * TS * rec.sigma0 * abs(v) / fc
        if stiff > n:
            n = min(MAX_SUBSTEPS, int(stiff) + 1)
    return n


@njit(cache=True, error_model="numpy", inline="always")
def _rk4(c, x, v, z, u, fc, fs_excess, f_rod, h):
    """One classical RK4 sub-step of length h (c: the axis' constants())."""
    k1x, k1v, k1z = _derivatives(c, x, v, z, u, fc, fs_excess, f_rod)
    k2x, k2v, k2z = _derivatives(c, x + 0.5 * h * k1x, v + 0.5 * h * k1v, z + 0.5 * h * k1z, u, fc, fs_excess, f_rod)
    k3x, k3v, k3z = _derivatives(c, x + 0.5 * h * k2x, v + 0.5 * h * k2v, z + 0.5 * h * k2z, u, fc, fs_excess, f_rod)
    k4x, k4v, k4z = _derivatives(c, x + h * k3x, v + h * k3v, z + h * k3z, u, fc, fs_excess, f_rod)
    v_end = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    z_end = z + h / 6.0 * (k1z + 2.0 * k2z + 2.0 * k3z + k4z)
    if c[10] == 1 and c[0] == 1:  # bristle_slip, friction on: loaded past the local level, they slip back to it
        z_max = _level(c, v_end, fc, fs_excess) / c[2]
        if abs(z_end) > z_max:
            z_end = math.copysign(z_max, z_end)
    return x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x), v_end, z_end


@njit(cache=True, error_model="numpy", inline="always")
def _end_sample(rec, c, x, v, z, u, fc, fs_excess, f_rod):
    """Store the sample's end state: stopped at the rod's ends, and at rest if it is."""
    if abs(x) > rec.end_stop:  # mechanical end of the rod
        x = math.copysign(rec.end_stop, x)
        v = 0.0
    rec.x, rec.v, rec.z = x, v, z
    rec.resting = 0
    if c[0] == 0:  # no friction: at rest only where nothing pushes, or it drifts on however slowly
        if abs(v) < REST_SPEED and c[6] * u + c[8] * c[9] == 0.0:
            rec.resting = 1
    elif abs(v) < REST_SPEED or abs(v) < 0.5 * rec.rest_creep * math.sqrt(c[2] * c[9]):
        _, accel, _ = _derivatives(c, x, v, z, u, fc, fs_excess, f_rod)  # only needed then
        if (abs(v) < REST_SPEED and abs(accel) < REST_ACCEL) or _creep_left(rec, c, x, v, z, accel, fc + fs_excess) < rec.rest_creep:
            rec.resting = 1
    if rec.resting == 1:
        rec.u_rest = u
        rec.f_rest = rec.f_ext


@njit(cache=True, error_model="numpy", inline="always")
def _creep_left(rec, c, x, v, z, accel, stiction):
    """The linear estimate of how far the axis still creeps as its bristles ring down: the
    offset from the equilibrium accel/omega^2, and what the speed still carries, as a swing
    (2|v|/omega) and as an overdamped drift (|v| damping/stiffness: all the damping, the
    motor's back-EMF, sigma1 and sigma2); omega and the stiffness those of the bristles where
    they are softest: loaded to a share L of stiction, LuGre's give sigma0*(1 - L) one way (none
    at stiction, where they slide). inf when CREEP_MARGIN times it might reach another count."""
    load = c[2] * abs(z) / stiction
    if load >= 1.0:
        return math.inf
    w2 = c[2] * (1.0 - load) * c[9]
    damping = c[7] + (c[3] + c[5]) * c[9]  # a_emf + (sigma1 + sigma2)/m, per second
    left = abs(v) * (2.0 / math.sqrt(w2) + damping / w2) + abs(accel) / w2
    counts = x / rec.resolution
    to_the_next_count = rec.resolution * (0.5 - abs(counts - math.floor(counts + 0.5)))
    return left if CREEP_MARGIN * left < to_the_next_count else math.inf


@njit(cache=True, error_model="numpy")
def physics_step(rec, u, fc, fs_excess, f_rod):
    """Advance one sample Ts under voltage u, with the local Coulomb level, stiction excess and
    washboard force (N).
    The caller skips it for an axis at_rest()."""
    x, v, z = rec.x, rec.v, rec.z
    c = constants(rec)
    n = _substeps(rec, v, fc)
    h = TS / n
    for _ in range(n):
        x, v, z = _rk4(c, x, v, z, u, fc, fs_excess, f_rod, h)
    _end_sample(rec, c, x, v, z, u, fc, fs_excess, f_rod)


@njit(cache=True, error_model="numpy")
def physics_step_pair(a, ua, fca, fsa, fra, b, ub, fcb, fsb, frb):
    """physics_step of two axes, their sub-steps taken side by side: the same arithmetic
    for each, but the two chains of dependent operations overlap in the CPU (each alone
    waits on its divisions and exp), so both take little longer than one."""
    xa, va, za = a.x, a.v, a.z
    xb, vb, zb = b.x, b.v, b.z
    ca, cb = constants(a), constants(b)
    na, nb = _substeps(a, va, fca), _substeps(b, vb, fcb)
    ha, hb = TS / na, TS / nb
    for k in range(max(na, nb)):
        if k < na:
            xa, va, za = _rk4(ca, xa, va, za, ua, fca, fsa, fra, ha)
        if k < nb:
            xb, vb, zb = _rk4(cb, xb, vb, zb, ub, fcb, fsb, frb, hb)
    _end_sample(a, ca, xa, va, za, ua, fca, fsa, fra)
    _end_sample(b, cb, xb, vb, zb, ub, fcb, fsb, frb)
