"""Every number of the simulated stage, in one versioned place.

Motor and wheel are Table I of Lim & Yang; friction is the LuGre model of their
Appendix (Eq. 12-14), calibrated so that the open-loop impulse of Fig. 9 comes out
as published (about 6 um final, 12 um peak); controller gains are Section IV's.
Bump PARAMS_VERSION whenever a default changes: results quote it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from drivers.protocol.vocabulary import PROFILE_ACCEL_RANGE, PROFILE_VMAX_RANGE, TICK_S

PARAMS_VERSION = "2026.12-6"

TS = TICK_S  # firmware sample period, s (the MC56F8335's fastest loop): the protocol's tick


@dataclass(frozen=True)
class MotorParams:
    """Namiki coreless DC motor driving the track through a friction wheel (Table I)."""

    R: float = 11.0  # armature resistance, ohm
    Kt: float = 12.7e-3  # torque constant, N*m/A
    Ke: float = 1.3e-3 * 60.0 / (2.0 * math.pi)  # back-EMF, 1.3 mV/rpm in V*s/rad
    J: float = 1.1e-7  # rotor inertia, 1.1 g*cm^2 in kg*m^2
    r: float = 1.542e-3  # wheel radius to the contact on the track, m
    u_max: float = 12.0  # supply, V (the drive saturates here)

    @property
    def accel_per_volt(self) -> float:
        """b = r*Kt/(J*R): track acceleration per volt, m/s^2/V."""
        return self.r * self.Kt / (self.J * self.R)

    @property
    def emf_rate(self) -> float:
        """a = Ke*Kt/(J*R): back-EMF damping rate, 1/s (1/tau)."""
        return self.Ke * self.Kt / (self.J * self.R)

    @property
    def mass(self) -> float:
        """Equivalent mass at the track, J/r^2, kg."""
        return self.J / self.r**2

    @property
    def inv_mass(self) -> float:
        """1/mass, for the hot loop (a product, not a division, per derivative)."""
        return 1.0 / self.mass


@dataclass(frozen=True)
class FrictionParams:
    """LuGre friction at the track (force in N), Eq. (12)-(14).

    The contact varies along the rod ("uneven contact surface"), drawn per axis from
    the seed: the Coulomb level by a few smooth harmonics, a waviness field, a
    micro-roughness of a few um (which decides where a slow stage finally sticks) and
    rare rough patches (where it may stick far from its target; none by default).
    Each axis scales it by its load and X adds its cable (AxisMechanics).
    """

    Fc: float = 1.40  # mean Coulomb force on X (load 1), N
    Fs_over_Fc: float = 1.25  # stiction / Coulomb
    vs: float = 1.0e-3  # Stribeck velocity, m/s
    sigma0: float = 1.6e5  # bristle stiffness, N/m
    sigma1: float = 5.0  # bristle damping, N*s/m
    # > 0: the bristle damping falls with speed, sigma1*exp(-(v/sigma1_speed)^2) (Canudas de Wit
    # et al. 1995), and acts on v (as z' in presliding): well damped at rest, little once sliding,
    # and passive where the Coulomb level falls under a moving stage (sigma1*z' is not: it feeds a
    # held stage's oscillation there, docs/plant-model.md "Fig. 12"). 0: sigma1*z', constant (default)
    sigma1_speed: float = 0.0  # m/s
    # 1: bristles loaded past the local level g(x, v)/sigma0 (the stage has moved onto a spot of
    # lower friction) slip back to it at once; 0: LuGre's z relaxes only as the stage moves (default)
    bristle_slip: int = 0
    sigma2: float = 0.4  # viscous, N*s/m
    harmonic_amplitude: float = 0.06  # each of n_harmonics, fraction of Fc
    n_harmonics: int = 3
    harmonic_wavelengths: tuple[float, ...] = (61e-3, 23e-3, 7.3e-3)  # m
    waviness_amplitude: float = 0.10  # std of a random field along the rod, fraction of Fc
    waviness_correlation: float = 150e-6  # its correlation length, m
    coulomb_roughness: float = 0.4  # std of the micro-roughness on Fc, fraction of Fc
    stiction_roughness: float = 0.5  # std of the micro-roughness on Fs - Fc, fraction of it
    roughness_correlation: float = 2e-6  # correlation length of the micro-roughness, m
    patch_density: float = 0.0  # rough patches per m of rod (Poisson); none by default since 2026.12-2
    patch_width: float = 100e-6  # their half-width, m
    patch_height: tuple[float, float] = (0.3, 1.5)  # their extra Coulomb level (uniform), fraction of Fc
    map_step: float = 0.5e-6  # grid of the tabulated Coulomb map, m
    map_margin: float = 5e-3  # the map runs this far past the limit switch (the rod's end stop is inside it), m
    coulomb_floor: float = 0.2  # the Coulomb level never drops below this fraction of Fc, however the fields add up
    # the rod's waviness under the wheel's preload: a tangential force N*h'(x) that depends on
    # where the stage is, not on where it came from (docs/plant-model.md, "Fig. 12"). Off (0)
    # by default: with it Fig. 9 and a held axis' rest are not yet met
    washboard_force: float = 0.0  # its std, N (at load 1); 0: none, the model of 2026.12-2 exactly
    washboard_correlation: float = 8e-6  # its correlation length (~ the wheel's contact width), m
    washboard_bound: float = 0.7  # at most this fraction of the rod's smooth Coulomb level: slopes within the friction angle

    @property
    def inv_vs(self) -> float:
        """1/vs, for the hot loop."""
        return 1.0 / self.vs


@dataclass(frozen=True)
class AxisMechanics:
    """What makes one axis differ from the other: X carries the Y stage, so its rods bear
    more load; X's cable drags, and catches on snags, in the outer + travel, and its loop
    flips over and pushes toward -x at the - end (docs/plant-model.md, "X and Y")."""

    load: float = 1.0  # normal load on the rods, relative to X (Fig. 9's axis): scales the friction
    cable_drag: float = 0.0  # extra Coulomb friction of the cable, growing as the square past its slack: this at +40 mm, N
    cable_slack: float = 25e-3  # the cable runs free up to here, m from centre
    cable_snag_density: float = 0.0  # places per m past the slack where the cable catches in its channel (Poisson)
    cable_snag_width: float = 150e-6  # their half-width, m
    cable_snag_height: tuple[float, float] = (1.5, 4.0)  # their extra Coulomb friction (uniform), N
    cable_flip_force: float = 0.0  # at the - end the cable's loop flips over and pushes toward -x with this, N
    cable_flip_at: float = -37.85e-3  # from here on, m
    cable_flip_length: float = 0.1e-3  # building up over this, m
    cable_flip_reach: float = 0.5e-3  # and gone again this far past cable_flip_at (the loop straightens), m


@dataclass(frozen=True)
class EncoderParams:
    resolution: float = 0.2e-6  # Renishaw scale + interpolator, m/count
    reference_noise: float = 2e-9  # interferometer noise (std), m


@dataclass(frozen=True)
class TravelParams:
    hard_limit: float = 40e-3  # limit switch, m from centre: fault when reached
    soft_limit: float = 39.5e-3  # targets beyond this are refused, m from centre
    end_stop_past_limit: float = 2e-3  # the rod's mechanical end, this far past the limit switch, m

    @property
    def end_stop(self) -> float:
        """Where the carriage physically stops, m from centre."""
        return self.hard_limit + self.end_stop_past_limit


@dataclass(frozen=True)
class ProfileParams:
    """Fig. 7 speed profile: trapezoid, triangle for short moves."""

    accel: float = 0.5  # m/s^2
    vmax: float = 24e-3  # m/s
    accel_range: tuple[float, float] = PROFILE_ACCEL_RANGE  # what SET_PROFILE accepts, m/s^2 (docs/protocol.md)
    vmax_range: tuple[float, float] = PROFILE_VMAX_RANGE  # m/s


@dataclass(frozen=True)
class SmcParams:
    """Eq. (4) with boundary layer (Section IV values) and its discrete-time reading.

    Literally, inside the boundary layer the velocity term of sigma gives a loop
    gain mu*Ts/d ~ 5.4 per sample: unstable at Ts = 102 us. We keep p1, p2, mu and d
    (so the static stiffness and the accuracy loss of Eq. (8) are the paper's) and
    weight the differenced velocity in sigma by lambda = kappa*d/(mu*Ts), which
    makes the per-sample reaching gain kappa (stable below 2); kappa = 0.6 damps
    the boundary-layer loop just past critical (zeta ~ 1.1). See docs/firmware.md.
    """

    p1: float = 1.0
    p2: float = 0.0077  # s
    mu: float = 1.068  # m/s^2... per Eq. (4): mu/p2 is an acceleration
    d: float = 20e-6  # boundary layer, m
    kappa: float = 0.6  # reaching gain per sample of the discrete reading
    # the settled hold: once a move is done the drive holds the static voltage of the count it
    # settled on while the encoder stays within this many counts of it (a one-count change does
    # not re-enter the reaching law and kick the stage); beyond, the law runs until the axis
    # has been still for the settle time, and holds again. 0: no hold, the law always runs
    hold_band_counts: float = 0.0

    @property
    def velocity_weight(self) -> float:
        return self.kappa * self.d / (self.mu * TS)


@dataclass(frozen=True)
class PidParams:
    """The original firmware's PID, gains read in volts per micrometre per sample.

    u = Kp*e + Ki*sum(e) + Kd*(e[k]-e[k-1]), e in um. The integral is separated
    (a cheap anti-windup): it accumulates only after the profile has ended and only
    while |e| <= integral_window. A stage that the PD part leaves stuck outside the
    window (on a snag of X's cable) stays there: the ~1 % of targets missed by 7.5-17 um.
    Ki and Kd are the paper's; Kp is not (its 0.28, read so, leaves the PD part stuck up
    to 10 um short anywhere on the rod: docs/firmware.md, "The original PID").
    """

    kp: float = 0.45  # V/um
    ki: float = 0.001  # V/(um*sample)
    kd: float = 0.7  # V/(um/sample)
    integral_window: float = 7.5e-6  # m
    integral_after_still_ticks: int = 49  # still (within one count) this long, 5 ms, before it integrates
    integral_dead_band_counts: float = 1.5  # nor within this of the setpoint (one count): no hunting at rest
    # its settle logic: done once within the tolerance for 250 ms; else once still
    # when 0.5 s have passed since the profile ended
    in_position_counts: int = 10
    in_position_ticks: int = 2451
    settle_timeout_ticks: int = 4902


@dataclass(frozen=True)
class FirmwareParams:
    settle_ticks: int = 294  # encoder still this long (30 ms) after the profile = settled
    still_counts: int = 1  # "still" tolerates a dithering count
    fine_tune_settle_ticks: int = 980  # still this long (100 ms) after a fine-tune shift: creep dies out
    fine_tune_threshold_counts: int = 9  # beyond 9 counts (1.8 um): see docs/firmware.md
    fine_tune_max_loops: int = 3
    following_error_limit: float = 2e-3  # m, fault beyond
    move_timeout: float = 3.0  # s after the profile ends without settling: stall fault
    push_threshold_counts: int = 25  # idle axis moved by hand more than 5 um: reported
    open_loop_max_ticks: int = 999_999  # the longest drive test OPEN_LOOP accepts (100 s)
    estop_brake_volts: float = 12.0  # dynamic braking: u = -k*v clamped to this

    @property
    def move_timeout_ticks(self) -> int:
        return int(round(self.move_timeout / TS))


@dataclass(frozen=True)
class StageParams:
    motor: MotorParams = field(default_factory=MotorParams)
    friction: FrictionParams = field(default_factory=FrictionParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    travel: TravelParams = field(default_factory=TravelParams)
    profile: ProfileParams = field(default_factory=ProfileParams)
    smc: SmcParams = field(default_factory=SmcParams)
    pid: PidParams = field(default_factory=PidParams)
    firmware: FirmwareParams = field(default_factory=FirmwareParams)
    x: AxisMechanics = field(default_factory=lambda: AxisMechanics(load=1.0, cable_drag=0.5, cable_snag_density=600.0,
                                                                     cable_flip_force=4.5))
    y: AxisMechanics = field(default_factory=lambda: AxisMechanics(load=0.9))
    # RK4 sub-steps per Ts for the physics, at least: one (since 2026.12-5; it was 2 with 4 per unit of
    # stiffness, and the Table II figures moved by less than 0.02 um: benchmarks/unit_speed.py)
    substeps: int = 1
    # and at least this many per unit of Ts*sigma0*|v|/Fc (the bristles' rate): RK4 is stable up to
    # 2.8 of it, and at 1 (since 2026.12-6; it was 3) the cruise takes one sub-step, not two
    stiff_substeps: float = 1.0
    # at rest once the estimate of the creep left is under this (m; 0: only below 1 nm/s): see physics.CREEP_MARGIN
    rest_creep: float = 1e-10
    friction_enabled: bool = True

    def mechanics(self, axis: int) -> AxisMechanics:
        """The mechanics of axis 0 (X) or 1 (Y)."""
        return self.y if axis == 1 else self.x

    def with_(self, **changes) -> StageParams:
        return replace(self, **changes)
