"""Every number of the simulated stepper stage (the paper's third system, a Keyence
VHX-6000-like XY stage driven open loop by stepper motors), in one versioned place.
Where each comes from: docs/stepper.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .params import EncoderParams, TravelParams

STEPPER_PARAMS_VERSION = "2026.12-stepper-2"


@dataclass(frozen=True)
class StepperMechanics:
    """1.8 deg hybrid stepper on a 1 mm lead screw, 25 microsteps per full step (0.2 um)."""

    full_step: float = 5e-6  # m: 1 mm lead / 200 full steps per turn
    lead: float = 1e-3  # m per screw turn
    # microstep nonlinearity and detent torque: a position error periodic in the full step
    microstep_error: tuple[float, float] = (0.30e-6, 0.10e-6)  # amplitudes of the 1st and 2nd harmonic, m
    # the lead screw after the factory's pitch-error table: what is left of it
    pitch_per_turn: float = 0.20e-6  # once-per-turn wobble (screw run-out), m
    pitch_residual: float = 0.35e-6  # std of the residual cumulative pitch error, m
    pitch_correlation: float = 4e-3  # its correlation length along travel, m
    # lost motion: the nut's backlash, taken up by the firmware's compensation steps
    backlash: float = 2.0e-6  # m, the nut's play (mean)
    backlash_variation: float = 0.08  # std of its variation along the screw, fraction of it
    # the force the motor has to deliver, as a fraction of its pull-out force: guide and nut drag ...
    drag_ratio: float = 0.06  # mean
    drag_variation: float = 0.2  # std of its variation along travel, fraction of it
    drag_correlation: float = 1e-3  # m
    # ... rare tight spots of guide and nut (dents, debris): a short stretch of extra drag
    tight_spot_density: float = 40.0  # per m of travel (Poisson)
    tight_spot_width: float = 10e-6  # half its length (flat top, soft edges), m
    tight_spot_height: tuple[float, float] = (0.70, 0.78)  # extra drag (uniform), fraction of the pull-out force
    # ... and the ramps: reflected inertia of rotor and carriage over the pull-out force
    inertia_ratio: float = 0.175  # s^2/m: 0.4 m/s^2 asks for 7 % of the pull-out force
    # the drive's axial compliance (nut, screw, bearings) under that force: pull-out force / axial stiffness
    axial_compliance: float = 3.0e-6  # m at pull-out (~500 N over ~170 N/um)
    lost_sync_steps: int = 4  # a rotor that falls out of step re-locks a whole electrical period (4 full steps) off
    map_step: float = 2e-6  # grid of the tabulated maps, m


@dataclass(frozen=True)
class StepperFirmware:
    accel: float = 0.4  # m/s^2 of the step-rate profile
    vmax: float = 20e-3  # m/s
    settle: float = 50e-3  # s after the last step before the move is reported done (ringing)
    approach_overtravel: float = 50e-6  # a move in -x runs this far past its target and comes back in +x, m


@dataclass(frozen=True)
class StepperParams:
    mechanics: StepperMechanics = field(default_factory=StepperMechanics)
    firmware: StepperFirmware = field(default_factory=StepperFirmware)
    encoder: EncoderParams = field(default_factory=EncoderParams)  # the protocol's count: one microstep
    travel: TravelParams = field(default_factory=TravelParams)

    @property
    def microsteps(self) -> int:
        return round(self.mechanics.full_step / self.encoder.resolution)


__all__ = ["STEPPER_PARAMS_VERSION", "StepperFirmware", "StepperMechanics", "StepperParams"]
