"""The kernel's numbers come from the params: the axis record, the firmware's limits, the
rod's end stop and the friction map follow StageParams; the impulse plan's Table I is
the paper's, which the simulated motor is built to."""

from __future__ import annotations

import dataclasses
from operator import attrgetter

import numpy as np
import pytest

from drivers.protocol.vocabulary import AxisState
from plant_sim.model import Rejected, Stage, StageParams
from plant_sim.model.axis_record import AXIS_FIELDS, new_axes
from plant_sim.model.friction_map import coulomb_map
from plant_sim.model.kernel import all_hold
from plant_sim.model.stage import MoveDone
from plant_sim.model.overrides import tunable, with_overrides
from plant_sim.model.params import AxisMechanics, MotorParams
from test_plans.impulse import PAPER_TABLE_I, frictionless_final_m


def test_every_parameter_in_the_axis_record_follows_the_params():
    """Each tunable number changed by half again: the record carries every one that it holds."""
    params = with_overrides(StageParams(), {name: value * 1.5 + 1 for name, value in tunable().items()})
    rec = new_axes(params, 2)
    from_params = [(name, path) for name, _, path in AXIS_FIELDS if isinstance(path, str)]
    assert len(from_params) > 30
    for name, path in from_params:
        assert rec[name].tolist() == [attrgetter(path)(params)] * 2, name


def test_the_open_loop_and_profile_ranges_are_the_params():
    stage = Stage(params=StageParams().with_(
        firmware=dataclasses.replace(StageParams().firmware, open_loop_max_ticks=10),
        profile=dataclasses.replace(StageParams().profile, accel_range=(0.1, 1.0), vmax_range=(1e-3, 0.05))))
    with pytest.raises(Rejected):
        stage.open_loop("X", 1.0, 11)
    stage.open_loop("X", 1.0, 10)
    stage.clear("X")
    for accel, vmax in ((2.0, 0.01), (0.05, 0.01), (0.5, 0.06)):
        with pytest.raises(Rejected):
            stage.set_profile("X", accel, vmax)
    stage.set_profile("X", 1.0, 0.05)
    Stage().set_profile("X", 2.0, 0.06)  # the defaults take them


@pytest.mark.parametrize("past_limit", [1e-3, 2e-3])
def test_the_carriage_stops_at_the_rods_end_past_the_limit_switch(past_limit):
    params = StageParams(friction_enabled=False)
    params = params.with_(travel=dataclasses.replace(params.travel, end_stop_past_limit=past_limit))
    stage = Stage(params=params)
    stage.open_loop("X", 12.0, 30_000)  # ~0.4 m/s: into the limit switch, then coasting into the end
    stage.run_for(0.5)
    assert stage.true_position_m("X") == params.travel.hard_limit + past_limit


def test_the_friction_map_spans_the_travel_and_its_margin_and_keeps_its_floor():
    friction = dataclasses.replace(StageParams().friction, map_margin=1e-3, coulomb_floor=0.9)
    travel = StageParams().travel
    x0, step, (coulomb, *_) = coulomb_map(friction, travel, seed=0, axis=0, mechanics=AxisMechanics())
    assert x0 == -(travel.hard_limit + 1e-3)
    assert x0 + (len(coulomb) - 1) * step == pytest.approx(travel.hard_limit + 1e-3, abs=step)
    assert coulomb.min() == pytest.approx(0.9 * friction.Fc)  # the floor is reached (rough patches aside)
    _, _, (default, *_) = coulomb_map(StageParams().friction, travel, seed=0, axis=0, mechanics=AxisMechanics())
    assert default.min() < 0.9 * friction.Fc


def test_the_simulated_motor_is_the_papers_table_i():
    motor = MotorParams()
    assert (motor.R, motor.Kt, motor.Ke, motor.J, motor.r) == dataclasses.astuple(PAPER_TABLE_I)
    frictionless = Stage(params=StageParams(friction_enabled=False))
    frictionless.open_loop("X", 12.0, 1)
    frictionless.run_for(0.2)
    assert frictionless.true_position_m("X") == pytest.approx(frictionless_final_m(), rel=1e-4)
    assert np.isclose(frictionless_final_m() * 1e6, 150, atol=5)  # Fig. 9's frictionless figure


def _a_session(stage: Stage) -> list:
    """Moves, dwells, a push, a drive test, an emergency stop: what each step leaves behind."""
    seen = []

    def note(events):
        seen.append((stage.tick, events, [(stage.status(a), stage.reference_m(a), stage.voltage(a)) for a in "XY"]))

    stage.set_controller("Y", "pid")
    for target in (1e-3, -0.4e-3, 2.5e-3):
        stage.move("X", target)
        stage.move("Y", -target)
        note(stage.run_for(0.8))
    stage.push("X", 3.0, 0.05)
    note(stage.run_for(0.6))
    stage.open_loop("Y", 6.0, 5)
    note(stage.run_for(0.3))
    stage.clear("Y")
    note(stage.estop() + stage.run_for(0.2))
    return seen


@pytest.mark.parametrize("overrides", [{}, {"smc.hold_band_counts": 3, "friction.sigma1_speed": 2e-5}],
                         ids=["default", "settled-hold"])
def test_samples_passed_over_while_every_axis_holds_end_as_if_run(overrides):
    """Traced at every tick, the kernel runs each sample; untraced, it passes over those where
    every axis holds (the dwells): the same events and readings, bit for bit."""
    params = with_overrides(StageParams(), overrides)
    every = Stage(seed=2, params=params)
    every.enable_trace(1, 1 << 14)
    assert _a_session(every) == _a_session(Stage(seed=2, params=params))


@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_a_settling_axis_at_rest_is_passed_over_up_to_the_sample_that_settles_it(controller):
    """While an axis settles at rest (encoder still, the law's voltage unchanged) the kernel may
    pass samples over, but never the one that settles it: traced at every tick (nothing passed
    over), run in one go (passed over) or a sample at a time, the move is done at the same tick
    with the same count."""
    params = with_overrides(StageParams(), {"firmware.settle_ticks": 3000})  # long enough to come to rest in
    traced, batched, stepped = (Stage(seed=1, params=params) for _ in range(3))
    traced.enable_trace(1, 1 << 15)
    for stage in (traced, batched, stepped):
        stage.set_controller("X", controller)
        stage.move("X", 1.3e-3)
    rec, bounds, done = stepped._axes[0], [], []
    while not done:
        done = [e for e in stepped.run(1) if isinstance(e, MoveDone)]
        n = all_hold(stepped._axes, stepped.tick)
        if n and rec["state"] == AxisState.SETTLING:
            bounds.append((n, int(rec["still"]), int(rec["in_position"])))
    assert bounds, "the axis never rested while it settled"
    if controller == "smc":
        assert all(n == 3000 - 1 - still for n, still, _ in bounds)  # up to, not past, the settling sample
    else:
        assert all(0 < n <= params.pid.in_position_ticks - 1 - in_position for n, _, in_position in bounds)
    assert traced.run_until_done("X") == batched.run_until_done("X") == done[0]


def test_an_axis_said_at_rest_creeps_less_than_its_margin_and_changes_no_count():
    """StageParams.rest_creep: an axis is at rest once the estimate of what is left of its creep
    is under 0.1 nm, with no count within physics.CREEP_MARGIN times it. Integrated on from there (8000
    samples, the same voltage and friction), every controller's axis stays within that margin
    of where it stopped (1 nm, half the interferometer's noise), on the same count; so does an
    axis at rest under a drive test's voltage, its bristles loaded near stiction (hostile round 15)."""
    targets = np.random.default_rng(5).uniform(-5e-3, 5e-3, 6)
    for volts in (2.3832, 1.5126, 3.9378):  # drive tests: at rest with the bristles loaded near stiction
        stage = Stage(seed=1)
        stage.open_loop("Y", volts, 999_999)
        _integrate_on_from_its_rest(stage, 1, ("open loop", volts))
    for seed, controller in enumerate(("smc", "smc-ft", "pid")):
        stage = Stage(seed=seed)
        stage.set_controller("X", controller)
        for target in targets:
            stage.move("X", float(target))
            stage.run_until_done("X")
            _integrate_on_from_its_rest(stage, 0, (controller, target))


def _integrate_on_from_its_rest(stage: Stage, i: int, case) -> None:
    """Run `stage` to axis i's next rest, then integrate a copy on for 8000 samples."""
    from plant_sim.model.kernel import interpolate
    from plant_sim.model.physics import CREEP_MARGIN, physics_step

    rec = stage._axes[i]
    while rec["resting"] != 1:
        stage.run(1)
    axes = stage._axes.copy()  # integrated on aside: the stage itself is left as it is
    on, x_rest = axes[i], float(rec["x"])
    friction = [interpolate(stage._maps[i, j], stage._map_x0, stage._map_inv_dx, x_rest) for j in range(3)]
    path = []
    for _ in range(8000):
        physics_step(on, float(on["u"]), *friction)
        path.append(float(on["x"]))
    assert np.abs(np.array(path) - x_rest).max() < CREEP_MARGIN * StageParams().rest_creep, case
    assert (np.floor(np.array(path) / on["resolution"] + 0.5) == int(rec["enc"])).all(), case


def test_the_sample_that_arms_the_settled_hold_again_is_not_passed_over():
    """An SMC axis nudged out of its settled hold's band (under the push threshold) comes to rest
    before it has been still for the settle time: the sample where it has is the one that arms
    the hold again (its count and voltage), so a batch must run it, not pass over it. New gains
    sent while idle show it: armed late, the hold would take them (hostile round 15)."""
    params = with_overrides(StageParams(), {"smc.hold_band_counts": 1, "firmware.settle_ticks": 2000})
    seen = []
    for every_tick in (True, False):
        stage = Stage(seed=3, params=params)
        if every_tick:
            stage.enable_trace(1, 1 << 15)
        stage.set_controller("X", "smc")
        stage.move("X", 1.0e-3)
        stage.run_until_done("X")
        stage.run(1000)
        stage.push("X", 1.3, 0.002)  # ~4 counts: out of the 1-count band
        stage.run(5000)
        stage.set_smc("X", 1.0, 0.0077, 2.0, 20e-6)
        stage.run(3000)
        seen.append((stage.axis_records().tobytes(), stage.true_position_m("X")))
    assert seen[0] == seen[1]


@pytest.mark.parametrize("volts, ticks", [(6.0, 100), (0.5, 10), (12.0, 1)])
def test_an_open_loop_drive_test_drives_its_volts_for_exactly_its_ticks(volts, ticks):
    stage = Stage(seed=0)
    stage.open_loop("X", volts, ticks)
    driven = []
    for _ in range(3 * ticks):
        stage.run(1)
        driven.append(stage.voltage("X"))
    assert driven == [volts] * ticks + [0.0] * (2 * ticks)


def test_a_frictionless_axis_under_a_voltage_however_small_is_never_at_rest():
    """Without friction only a zero net force leaves the axis where it is: 50 nV drift it on."""
    stage = Stage(seed=0, params=StageParams(friction_enabled=False))
    stage.open_loop("X", 5e-8, 999_999)
    stage.run(20_000)
    assert stage._axes[0]["resting"] == 0 and stage._axes[0]["v"] > 0
