"""The simulated stage against the paper, on fast subsets (full figures: benchmarks/paper_figures.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from drivers.protocol import AxisState, ErrorCode, Fault
from plant_sim.model import TS, FaultRaised, MoveDone, Pushed, Rejected, Stage, StageParams
from plant_sim.model.calibration import direction_of_travel_bias, fig9, fig13, histogram_counts, impulse, scored_moves
from plant_sim.model.friction_map import coulomb_map
from plant_sim.model.overrides import with_overrides
from plant_sim.model.params import AxisMechanics
from test_plans.scoring import error_stats
from test_plans.targets import fig11_targets, random_targets


def test_fig9_impulse_frictionless_and_with_friction():
    result = fig9()
    assert result["frictionless_final_um"] == pytest.approx(150, abs=5)
    assert result["friction_final_um"] == pytest.approx(6, abs=1.5)
    assert result["friction_peak_um"] == pytest.approx(12, abs=2)


def test_frictionless_impulse_is_v0_times_tau():
    stage = Stage(params=StageParams(friction_enabled=False))
    final, peak = impulse(stage)
    motor = stage.params.motor
    a, v_inf = motor.emf_rate, 12.0 * motor.accel_per_volt / motor.emf_rate
    v_end = v_inf * (1 - np.exp(-a * TS))  # speed when the pulse ends
    x_end = v_inf * TS - v_end / a  # distance covered during the pulse
    assert final == pytest.approx((x_end + v_end / a) * 1e6, rel=1e-4)
    assert peak == pytest.approx(final, rel=1e-3)


SWEEP_SUBSET = fig11_targets(250)[::6]  # every 6th Fig. 11 target: 948 moves, the same mix of step sizes


PAPER_TABLE2_SMC = {"X": (81.02, 1.7486), "Y": (85.43, 1.5438)}  # % within +-2 um, std


@pytest.mark.parametrize("axis", ["X", "Y"])
def test_table2_smc_without_fine_tuning_spreads_like_the_paper(axis):
    """Per axis (the full sweep is within +-3 % and +-0.2 um: benchmarks/paper_figures.py;
    this subset of a sixth gets a little more room)."""
    stats = error_stats(scored_moves(axis, "smc", SWEEP_SUBSET))
    pct, std = PAPER_TABLE2_SMC[axis]
    assert abs(stats["pct_within_tol"] - pct) <= 4
    assert abs(stats["std_um"] - std) <= 0.25
    assert abs(stats["mean_um"]) < 0.3  # the paper's Y mean (+0.29 um) is not modelled


@pytest.mark.parametrize("axis", ["X", "Y"])
def test_table2_fine_tuning_holds_every_target_within_2um(axis):
    stats = error_stats(scored_moves(axis, "smc-ft", SWEEP_SUBSET))
    assert stats["pct_within_tol"] == 100
    assert stats["std_um"] <= 1.3


def test_table3_pid_misses_a_few_targets_by_7_to_17um_and_smc_ft_none():
    targets = random_targets(400, seed=0)
    pid = scored_moves("X", "pid", targets)
    misses = np.abs(pid[np.abs(pid) > 2])
    assert 1 <= misses.size <= 16  # 0.25-4 % of 400: the paper's 1.2 % with room for chance
    assert np.all((misses >= 7) & (misses <= 17))
    assert np.all(np.abs(scored_moves("X", "smc-ft", targets)) <= 2)


def test_pid_misses_come_from_integral_separation():
    """The PID's misses are targets where the PD part left the stage stuck outside the
    integral window: widen the window past the misses and they are gone."""
    targets = random_targets(400, seed=0)
    pid = scored_moves("X", "pid", targets)
    missed = targets[np.abs(pid) > 2]
    assert missed.size
    base = StageParams()
    wide = base.with_(pid=replace(base.pid, integral_window=40e-6))
    stage = Stage(params=wide)
    stage.set_controller("X", "pid")
    for target in missed:
        stage.move_and_wait("X", float(target) - 1e-3)
        stage.move_and_wait("X", float(target))
        stage.run_for(0.5)
        assert abs(stage.reference_m("X") - target) <= 2e-6


def test_pid_misses_are_in_the_outer_travel_all_short_and_come_from_the_cable():
    """Table III: X's cable catches on snags beyond +25 mm; arriving there from the centre, the
    PD part is left stuck short (negative error) outside the integral window, by 7.5-17 um as the
    snag holds it. Without the snags those targets are met (the cable's smooth drag alone
    leaves the PD part inside the window)."""
    targets = random_targets(400, seed=0)
    pid = scored_moves("X", "pid", targets)
    missed = np.abs(pid) > 2
    assert missed.sum() >= 2
    assert np.all((targets[missed] >= StageParams().x.cable_slack) | (targets[missed] <= StageParams().x.cable_flip_at))
    assert np.all(pid[missed] < 0)
    sizes = -pid[missed]
    window_um = StageParams().pid.integral_window * 1e6
    assert np.all((sizes >= window_um - 0.2) & (sizes <= 17))  # the window is their floor
    assert sizes.min() < 10 and np.ptp(sizes) >= 1  # below the old 13 um floor, and spread
    base = StageParams()
    no_snags = base.with_(x=replace(base.x, cable_snag_density=0.0, cable_flip_force=0.0))
    stage = Stage(params=no_snags)
    stage.set_controller("X", "pid")
    for target in targets[missed]:
        stage.move_and_wait("X", float(target) - 1e-3)
        stage.move_and_wait("X", float(target))
        stage.run_for(0.5)
        assert abs(stage.reference_m("X") - target) <= 2e-6


def test_at_the_minus_end_the_cable_pushes_the_pid_past_its_target_and_the_smc_holds_it():
    """Table III's two misses at -37.9 mm are negative too: overshot. Past -37.85 mm the cable's
    loop flips over and pushes toward -x; the PD part holds against it only once the stage is
    past the target by more than the integral window. SMC + fine tuning holds it within 2 um,
    and comes to rest (no hunting under the held force). Without the flip the PID meets it."""
    base = StageParams()
    target = -37.95e-3
    for params, controller in ((base, "pid"), (base, "smc-ft"), (base.with_(x=replace(base.x, cable_flip_force=0.0)), "pid")):
        stage = Stage(params=params)
        stage.set_controller("X", controller)
        stage.move_and_wait("X", -30e-3)
        stage.move_and_wait("X", target)
        stage.run_for(0.5)
        error_um = (stage.reference_m("X") - target) * 1e6
        if controller == "pid" and params is base:
            assert -17 < error_um < -base.pid.integral_window * 1e6
        else:
            assert abs(error_um) <= 2
        assert stage._axes["resting"][0] == 1
    stage = Stage()
    stage.move_and_wait("X", target)
    stage.estop()  # drive off: the push slides it on, but only until the flipped loop has relaxed
    stage.run_for(1.0)
    assert -base.travel.hard_limit + 1e-3 < stage.reference_m("X") < target


def test_pid_pd_part_alone_stops_inside_the_window_where_the_cable_is_free():
    """Why the window can be 7.5 um: without the integral, the PD part leaves the stage stuck
    short by the rod's friction over Kp, well inside the window, wherever the cable is free."""
    base = StageParams()
    no_integral = base.with_(pid=replace(base.pid, integral_window=0.0))
    targets = random_targets(400, seed=0)
    targets = targets[np.abs(targets) < base.x.cable_slack][:150]
    errors = np.abs(scored_moves("X", "pid", targets, no_integral))
    assert np.median(errors) > 1  # the PD part does leave it short ...
    assert errors.max() < base.pid.integral_window * 1e6 - 0.5  # ... but inside the window


def test_x_carries_y_so_y_spreads_less():
    """Table II per axis: Y's rods bear less load (it does not carry X). Give Y the X axis'
    mechanics and the difference is gone."""
    x, y = (error_stats(scored_moves(a, "smc", SWEEP_SUBSET)) for a in "XY")
    assert y["std_um"] < x["std_um"] - 0.1
    assert y["pct_within_tol"] > x["pct_within_tol"] + 2
    base = StageParams()
    y_alike = error_stats(scored_moves("Y", "smc", SWEEP_SUBSET, base.with_(y=AxisMechanics())))
    assert y_alike["std_um"] > y["std_um"] + 0.1


def test_the_cable_adds_friction_only_on_x_beyond_its_slack():
    """A smooth drag growing as the square past the slack, and snags no higher than their
    highest (overlapping ones do not add up); at the - end a push toward -x: X only."""
    base = StageParams()
    no_cable = replace(base.x, cable_drag=0.0, cable_snag_density=0.0, cable_flip_force=0.0)
    with_cable, without = Stage(), Stage(params=base.with_(x=no_cable))
    extra = with_cable._maps[0, 0] - without._maps[0, 0]
    x = with_cable._map_x0 + np.arange(extra.size) / with_cable._map_inv_dx
    past = x > base.x.cable_slack
    assert np.all(extra[~past] == 0)
    drag = base.x.cable_drag * ((x[past] - base.x.cable_slack) / (40e-3 - base.x.cable_slack)) ** 2
    snags = extra[past] - drag
    assert snags.min() > -1e-12 and snags.max() <= base.x.cable_snag_height[1]
    assert snags.max() > base.x.cable_snag_height[0]
    assert 0.05 < np.mean(snags > 0.5) < 0.4  # a few per mm of the cable's run, not all of it
    push = with_cable._maps[0, 2] - without._maps[0, 2]  # the loop's flip at the - end
    flip = base.x.cable_flip_at
    reach, full = base.x.cable_flip_reach, (x <= flip - base.x.cable_flip_length) & (x >= flip - base.x.cable_flip_reach / 2)
    assert np.all(push[(x >= flip) | (x <= flip - reach)] == 0) and np.all(push <= 0)
    assert full.any() and np.all(push[full] == pytest.approx(-base.x.cable_flip_force))
    assert np.array_equal(with_cable._maps[1], without._maps[1])  # Y has none


@pytest.mark.xfail(strict=True, reason="issue 11 Fig. 12 not reached: SMC stops short in the direction of travel "
                   "(bias ~0.9 std, bimodal); the washboard that removes it is off (Fig. 9, a held axis' rest): "
                   "see docs/plant-model.md 'Fig. 12'")
def test_fig12_smc_stops_without_a_direction_of_travel_bias():
    errors = scored_moves("X", "smc", SWEEP_SUBSET)
    bias = direction_of_travel_bias(SWEEP_SUBSET, errors)
    assert abs(bias) <= 0.3 * errors.std()


WASHBOARD = {"friction.washboard_force": 0.55, "smc.kappa": 0.9, "friction.sigma1": 2.0}  # docs/plant-model.md, "Fig. 12"


def _washboard_friction(**changes):
    base = StageParams().friction
    return replace(base, **{k.split(".")[1]: v for k, v in WASHBOARD.items() if k.startswith("friction.")}, **changes)


def test_the_washboard_is_off_by_default_and_off_is_the_rod_without_it():
    """washboard_force 0 is the model without it, whatever its other numbers; on, it leaves
    the friction maps as they were (its own random stream) and adds only f_rod."""
    travel = StageParams().travel
    _, _, default = coulomb_map(StageParams().friction, travel, seed=0, axis=0, mechanics=AxisMechanics())
    assert np.all(default[2] == 0)
    _, _, on = coulomb_map(_washboard_friction(), travel, seed=0, axis=0, mechanics=AxisMechanics())
    np.testing.assert_array_equal(on[:2], default[:2])
    assert on[2].std() > 0.4
    off_but_retuned = StageParams().with_(friction=replace(
        StageParams().friction, washboard_correlation=50e-6, washboard_bound=0.3))
    targets = SWEEP_SUBSET[:40]
    np.testing.assert_array_equal(scored_moves("X", "smc", targets, off_but_retuned), scored_moves("X", "smc", targets))


def test_the_washboard_is_no_steeper_than_the_friction_angle():
    """|f_rod| stays within washboard_bound of the smooth Coulomb level (the map without its
    micro-roughness), and the bound is reached where the field would go past it."""
    friction = _washboard_friction()
    travel = StageParams().travel
    _, _, maps = coulomb_map(friction, travel, seed=1, axis=0, mechanics=AxisMechanics())
    _, _, smooth = coulomb_map(replace(friction, coulomb_roughness=0.0), travel, seed=1, axis=0, mechanics=AxisMechanics())
    bound = friction.washboard_bound * smooth[0]
    assert np.all(np.abs(maps[2]) <= bound + 1e-12)
    assert np.mean(np.abs(maps[2]) >= bound - 1e-12) > 0.01


def test_with_the_washboard_smc_stops_around_its_target_not_short_of_it():
    """The mechanism the default leaves off (docs/plant-model.md, "Fig. 12"): the servo
    balances the rod's position force, which does not depend on the direction of travel, so
    the errors are one hump around zero; without it the same moves stop short."""
    targets = fig11_targets(250)[::12]
    params = with_overrides(StageParams(), WASHBOARD)
    errors = scored_moves("X", "smc", targets, params)
    bias = direction_of_travel_bias(targets, errors)
    assert abs(bias) <= 0.3 * errors.std()
    counts, edges = histogram_counts(errors)
    assert abs(edges[np.argmax(counts)] + 0.25) <= 1.0  # the tallest 0.5 um bin within 1 um of zero
    without = scored_moves("X", "smc", targets, StageParams().with_(smc=params.smc))
    assert direction_of_travel_bias(targets, without) < -0.3 * without.std()


def _moves_after_which_a_held_axis_still_moves(params, axis, controller, targets, hold_s=2.0):
    """Targets after which the axis, done and held for hold_s, changed its encoder count or is not at rest."""
    stage = Stage(params=params)
    stage.set_controller(axis, controller)
    moving = []
    for target in targets:
        stage.move_and_wait(axis, float(target))
        stage.run_for(0.5)
        before = stage.encoder_counts(axis)
        stage.run_for(hold_s)
        if stage.encoder_counts(axis) != before or not stage.is_quiescent():
            moving.append(float(target))
    return moving


@pytest.mark.parametrize("axis", ["X", "Y"])
@pytest.mark.parametrize("controller", ["smc", "smc-ft", "pid"])
def test_held_axes_come_to_rest(axis, controller):
    """After each move the axis holds still: no count changes over 2 s and the physics at rest."""
    assert _moves_after_which_a_held_axis_still_moves(StageParams(), axis, controller, fig11_targets(250)[::120]) == []


def test_with_the_washboard_a_held_smc_axis_hunts():
    """Why the washboard is off (docs/plant-model.md, "Fig. 12"): resting with its bristles
    unloaded, the stage is kicked by the SMC at each count change and does not come to rest."""
    params = with_overrides(StageParams(), WASHBOARD)
    assert _moves_after_which_a_held_axis_still_moves(params, "Y", "smc", fig11_targets(250)[::60])


def test_the_settled_hold_drives_one_voltage_while_the_encoder_stays_in_its_band():
    """smc.hold_band_counts (off by default): once a move is done a count change inside the
    band does not re-enter the reaching law; the voltage is the static one of the settled count."""
    assert StageParams().smc.hold_band_counts == 0
    params = with_overrides(StageParams(), {**WASHBOARD, "smc.hold_band_counts": 3})
    stage = Stage(params=params)
    stage.set_controller("Y", "smc")
    smc = params.smc
    changed_inside = 0
    for target in fig11_targets(250)[::60][:12]:
        stage.move_and_wait("Y", float(target))
        rec = stage._rec("Y")
        settled_count = int(rec["enc"])
        e1 = stage.axis_records()[1]["target"] - settled_count * params.encoder.resolution
        static = smc.mu / smc.p2 * max(-1.0, min(1.0, smc.p1 * e1 / smc.d)) / params.motor.accel_per_volt
        stage.enable_trace(1, 4096)
        stage.run_for(0.2)
        trace = stage.take_trace()
        stage.enable_trace(0)
        inside = np.abs(trace["Y.encoder"] - settled_count) <= 3
        assert inside[0]
        until_out = np.cumprod(inside).astype(bool)  # up to the first sample outside, if any
        np.testing.assert_allclose(trace["Y.voltage"][until_out], static, rtol=0, atol=1e-12)
        changed_inside += np.unique(trace["Y.encoder"][until_out]).size > 1
    assert changed_inside  # the stage did change counts inside the band (without the hold: kicks)


def test_falling_bristle_damping_is_off_by_default_and_falls_with_speed():
    """friction.sigma1_speed vd (off by default: sigma1*z'): the damping force is
    sigma1*exp(-(v/vd)^2)*v, all of sigma1 at rest, nearly none at a few vd."""
    from plant_sim.model.axis_record import new_axes
    from plant_sim.model.physics import _derivatives, constants

    assert StageParams().friction.sigma1_speed == 0
    params = with_overrides(StageParams(), {"friction.sigma1": 150.0, "friction.sigma1_speed": 2e-5})
    rec = new_axes(params, 1)[0]
    f = params.friction
    z, u = 1e-6, 0.0

    def damping(v):  # the friction force less its spring and viscous parts
        _, accel, _ = _derivatives(constants(rec), 0.0, v, z, u, f.Fc, 0.0, 0.0)
        force = -(accel + rec["a_emf"] * v) * rec["mass"]
        return force - f.sigma0 * z - f.sigma2 * v

    for v in (1e-6, 1e-5, 2e-5, 6e-5):
        assert damping(v) == pytest.approx(150.0 * np.exp(-((v / 2e-5) ** 2)) * v, rel=1e-9, abs=1e-15)


def test_bristle_slip_is_off_by_default_and_keeps_the_bristles_within_the_local_level():
    """friction.bristle_slip: bristles loaded past g/sigma0 (the stage has come onto a spot of
    lower friction) slip back to it at once; without it LuGre leaves them there."""
    from plant_sim.model.axis_record import new_axes
    from plant_sim.model.physics import _rk4, constants

    assert StageParams().friction.bristle_slip == 0
    f = StageParams().friction
    fc, fs_excess, v = 0.5 * f.Fc, 0.0, 1e-6  # a spot of half the mean level
    z = f.Fc / f.sigma0  # loaded to the mean level
    for slip, expect_clipped in ((0, False), (1, True)):
        rec = new_axes(with_overrides(StageParams(), {"friction.bristle_slip": slip}), 1)[0]
        _, _, z_end = _rk4(constants(rec), 0.0, v, z, 0.0, fc, fs_excess, 0.0, TS / 2)
        assert (z_end == pytest.approx(fc / f.sigma0, rel=1e-12)) == expect_clipped
        assert abs(z_end) <= z


def test_fig13_smc_follows_the_profile_better_than_pid():
    pid, smc = fig13("pid"), fig13("smc-ft")
    assert smc["peak_tracking_error_um"] < pid["peak_tracking_error_um"]
    assert smc["speed_ripple_mm_s"] < pid["speed_ripple_mm_s"]


def test_literal_smc_is_unstable_at_this_sample_rate():
    """Velocity weight p2 taken literally (kappa = mu*Ts/d ~ 5.4): the boundary layer loop
    limit-cycles at Nyquist with nearly the full switching voltage."""
    base = StageParams()
    literal = base.with_(smc=replace(base.smc, kappa=base.smc.mu * TS / base.smc.d))
    stage = Stage(params=literal)
    stage.set_controller("X", "smc")
    stage.enable_trace(1, 4096)
    stage.move("X", 1e-3)
    stage.run_for(0.2)
    u = stage.take_trace()["X.voltage"][-500:]
    assert np.mean(np.sign(u[1:]) != np.sign(u[:-1])) > 0.4
    assert np.abs(u).max() > 8


def test_same_seed_same_results_other_seed_other_rod():
    targets = random_targets(30, seed=3)
    a = scored_moves("X", "smc", targets, seed=5)
    b = scored_moves("X", "smc", targets, seed=5)
    c = scored_moves("X", "smc", targets, seed=6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_move_done_reports_position_time_and_fine_tune_loops():
    stage = Stage()
    stage.set_controller("X", "smc-ft")
    done = stage.move_and_wait("X", 3e-3)
    assert isinstance(done, MoveDone) and done.axis == "X" and not done.stopped
    assert abs(done.position_counts - 15000) <= 9
    assert done.position_counts == stage.encoder_counts("X")
    assert 0 <= done.fine_tune_loops <= 3
    profile_time = 3e-3 / 24e-3 + 24e-3 / 0.5
    assert profile_time < done.settle_time_s < profile_time + 0.5
    assert stage.status("X").state == AxisState.IDLE


def test_profile_is_triangle_for_short_moves_and_settable():
    stage = Stage()
    stage.set_profile("X", accel=0.5, vmax=24e-3)
    short = stage.move_and_wait("X", 200e-6)  # 2*sqrt(d/a) = 40 ms of profile
    assert 0.04 < short.settle_time_s < 0.04 + 0.3
    stage.set_profile("X", accel=2.0, vmax=48e-3)
    fast = stage.move_and_wait("X", 10.2e-3)
    assert fast.settle_time_s < 10e-3 / 48e-3 + 48e-3 / 2.0 + 0.3
    with pytest.raises(Rejected) as err:
        stage.set_profile("X", accel=-1, vmax=1e-3)
    assert err.value.code == ErrorCode.BAD_PARAMETER


def test_target_beyond_travel_is_refused_and_changes_nothing():
    stage = Stage()
    stage.move_and_wait("X", 1e-3)
    before = stage.status("X")
    for bad in (39.6e-3, -45e-3, float("nan")):
        with pytest.raises(Rejected) as err:
            stage.move("X", bad)
        assert err.value.code == ErrorCode.BEYOND_TRAVEL
    stage.run_for(0.1)
    after = stage.status("X")
    assert (after.state, after.position_counts, after.target_counts) == (before.state, before.position_counts, before.target_counts)
    with pytest.raises(Rejected) as err:
        stage.move("Z", 0.0)
    assert err.value.code == ErrorCode.UNKNOWN_AXIS


def test_busy_axis_refuses_a_second_move():
    stage = Stage()
    stage.move("X", 5e-3)
    stage.run_for(0.01)
    with pytest.raises(Rejected) as err:
        stage.move("X", 1e-3)
    assert err.value.code == ErrorCode.BUSY


def test_stop_decelerates_on_the_profile_and_reports_a_stopped_move():
    stage = Stage()
    stage.move("X", 20e-3)
    stage.run_for(0.2)  # cruising at 24 mm/s
    stage.stop("X")
    done = stage.run_until_done("X")
    assert done.stopped
    travelled = done.position_counts * 0.2e-6
    assert 3e-3 < travelled < 6e-3  # well short of 20 mm: ~0.2 s at speed + 0.58 mm ramp


def test_emergency_stop_halts_within_a_few_micrometres_and_latches():
    stage = Stage()
    stage.move("X", 20e-3)
    stage.run_for(0.3)
    stage.estop()
    at_stop = stage.true_position_m("X")
    stage.run_for(0.05)
    assert abs(stage.true_position_m("X") - at_stop) < 50e-6
    assert stage.status("X").state == AxisState.ESTOP
    with pytest.raises(Rejected) as err:
        stage.move("X", 0.0)
    assert err.value.code == ErrorCode.FAULTED
    stage.clear("X")
    stage.move_and_wait("X", 0.0)
    stage.run_for(0.5)
    assert abs(stage.reference_m("X")) <= 2e-6


def test_a_move_ended_by_estop_or_clear_is_reported_aborted():
    stage = Stage()
    stage.move("X", 20e-3)
    stage.run_for(0.1)
    ended = stage.estop()
    assert [(e.axis, e.stopped, e.aborted) for e in ended] == [("X", True, True)]  # Y had no move
    assert ended[0].settle_ticks == round(0.1 / TS) and ended[0].position_counts == stage.encoder_counts("X")
    assert stage.clear("X") == [] and stage.clear("Y") == []  # no move left to end
    stage.move("Y", 5e-3)
    stage.run_for(0.05)
    (cleared,) = stage.clear("Y")
    assert cleared.aborted and stage.status("Y").state == AxisState.IDLE


def test_a_fault_during_a_move_ends_it_aborted_after_the_fault():
    stage = Stage()
    stage.set_pid("X", 0.0, 1e-9, 0.0)  # no gain: it cannot follow the profile
    stage.set_controller("X", "pid")
    stage.move("X", 20e-3)
    events = stage.run_for(1.0, stop_on_event=True)
    assert [type(e) for e in events] == [FaultRaised, MoveDone]
    fault, done = events
    assert fault.faults == Fault.FOLLOWING_ERROR and done.aborted and done.stopped and done.tick == fault.tick


def test_push_by_hand_is_reported_and_the_next_move_still_lands():
    stage = Stage()
    stage.move_and_wait("X", 2e-3)
    stage.run_for(0.1)
    stage.push("X", force_n=8.0, duration_s=0.03)
    events = stage.run_for(0.5)
    pushed = [e for e in events if isinstance(e, Pushed)]
    assert pushed and pushed[0].position_counts > 10000 + 25
    assert stage.status("X").state == AxisState.IDLE
    stage.move_and_wait("X", 2e-3)
    stage.run_for(0.5)
    assert abs(stage.reference_m("X") - 2e-3) <= 2e-6


def test_running_into_the_travel_limit_faults_the_axis():
    stage = Stage()
    stage.move_and_wait("X", 39e-3)
    stage.push("X", force_n=20.0, duration_s=0.3)
    events = stage.run_for(0.5)
    faults = [e for e in events if isinstance(e, FaultRaised)]
    assert faults and faults[0].faults & Fault.TRAVEL_LIMIT
    assert stage.status("X").state == AxisState.FAULT


def test_set_zero_moves_the_origin_of_encoder_and_reference():
    stage = Stage()
    stage.move_and_wait("Y", 5e-3)
    stage.run_for(0.2)
    stage.set_zero("Y")
    assert stage.encoder_counts("Y") == 0
    assert abs(stage.reference_m("Y")) < 1e-8
    stage.move_and_wait("Y", 1e-3)
    stage.run_for(0.5)
    assert abs(stage.reference_m("Y") - 1e-3) <= 2e-6
    assert abs(stage.true_position_m("Y") - 1e-3) <= 2e-6


def test_trace_records_every_decimated_tick():
    stage = Stage()
    stage.enable_trace(10)
    stage.move("X", 1e-3)
    stage.run(1000)
    tr = stage.take_trace()
    assert np.array_equal(tr["tick"], np.arange(0, 1000, 10))
    assert tr["X.target"][-1] == pytest.approx(1e-3)
    assert np.all(np.diff(tr["X.profile"]) >= 0)
    assert set(np.unique(tr["X.state"])) <= {AxisState.MOVING, AxisState.SETTLING}
    assert np.all(tr["Y.encoder"] == 0)
    assert stage.take_trace()["tick"].size == 0


def test_a_landing_is_traced_at_every_tick_from_the_profile_end_to_move_done():
    def run(landing: int):
        stage = Stage(seed=3)
        stage.enable_trace(490, landing=landing)
        stage.move("X", 1e-3)
        done = stage.run_until_done("X")
        stage.run(4902)
        return done, stage.take_trace()

    done, tr = run(1)
    plain_done, plain = run(0)
    assert done == plain_done  # the trace changes nothing the stage does
    overview = tr["tick"] % 490 == 0
    for name in plain:  # the overview frames are those of a stage tracing no landing
        np.testing.assert_array_equal(tr[name][overview], plain[name])
    settling = np.flatnonzero(tr["X.state"] == AxisState.SETTLING)
    first, last = tr["tick"][settling[0]], done.tick
    assert tr["X.state"][settling[0] - 1] == AxisState.MOVING  # no frame of the profile but the overview's
    np.testing.assert_array_equal(tr["tick"][(tr["tick"] >= first) & (tr["tick"] <= last)], np.arange(first, last + 1))
    assert tr["X.state"][tr["tick"] == last] == AxisState.IDLE  # the MOVE_DONE tick, then the overview again
    assert np.all(tr["tick"][tr["tick"] > last] % 490 == 0)
    assert first - tr["tick"][settling[0] - 1] > 1  # the profile's end: the first settling tick of the stage
    assert done.settle_ticks >= last - first


def test_a_run_with_a_rows_limit_returns_once_it_has_traced_that_many_and_changes_nothing_else():
    """plant-sim's lockstep batches: long, but handing on at most so many trace rows at a time."""
    def run(rows_limit):
        stage = Stage(seed=3)
        stage.enable_trace(490, landing=1)
        stage.move("X", 1e-3)
        stage.move("Y", -2e-3)
        rows, events, calls = [], [], 0
        while stage.tick < 20_000:
            before = stage.trace_rows
            events += stage.run(20_000 - stage.tick, rows_limit=rows_limit)
            rows.append(stage.trace_rows - before)
            calls += 1
        return stage.axis_records().tobytes(), events, stage.take_trace(), rows, calls

    records, events, trace, rows, calls = run(None)
    limited_records, limited_events, limited_trace, limited_rows, limited_calls = run(100)
    assert calls == 1 and sum(rows) > 1000  # the landings at every tick
    assert limited_calls > sum(rows) // 100 and max(limited_rows) <= 100  # returned at each hundred
    assert limited_records == records and limited_events == events
    for name in trace:
        np.testing.assert_array_equal(limited_trace[name], trace[name])


def test_trace_is_whole_across_full_buffers_takes_and_rate_changes():
    stage = Stage()
    stage.enable_trace(1, buffer_rows=7)  # fills (and is set aside) every 7 ticks
    stage.move("X", 1e-3)
    ticks = []
    for n in (5, 9, 3, 14, 1):
        stage.run(n)
        assert stage.trace_rows == stage.tick - (ticks[-1] + 1 if ticks else 0)
        if n == 3:
            ticks += stage.take_trace()["tick"].tolist()
    stage.enable_trace(4, buffer_rows=2)  # rows pending at the change are kept
    stage.run(20)
    ticks += stage.take_trace()["tick"].tolist()
    assert ticks == list(range(0, 32)) + list(range(32, 52, 4))
    assert stage.trace_rows == 0


def test_reference_sensor_has_nanometre_noise_around_the_true_position():
    stage = Stage()
    stage.move_and_wait("X", 1e-3)
    stage.run_for(0.2)
    stage.enable_trace(1)
    stage.run(2000)
    tr = stage.take_trace()
    noise = tr["X.reference"] - stage.true_position_m("X")
    assert 1e-9 < noise.std() < 4e-9
    assert abs(noise.mean()) < 0.5e-9


def test_quiescent_once_everything_is_at_rest():
    stage = Stage()
    stage.move("X", 1e-3)
    assert not stage.is_quiescent()
    stage.run_until_done("X")
    stage.run_for(0.2)
    assert stage.is_quiescent()


def test_not_quiescent_while_driven_open_loop_or_pushed():
    stage = Stage()
    stage.run_for(0.1)
    assert stage.is_quiescent()
    stage.open_loop("Y", 0.0, 50)  # 0 V, but the drive test is still running
    assert not stage.is_quiescent()
    stage.run(60)
    stage.clear("Y")
    stage.run_for(0.1)
    assert stage.is_quiescent()
    stage.push("X", 0.01, 0.01)
    assert not stage.is_quiescent()
    stage.run_for(1.0)
    assert stage.is_quiescent()


def test_the_kernel_cache_is_keyed_by_every_file_a_kernel_is_defined_in():
    import sys
    from pathlib import Path

    from plant_sim.model.numba_cache import kernel_sources, kernels

    defined_in = {Path(sys.modules[kernel.__module__].__file__) for kernel in kernels()}
    assert len(defined_in) >= 4 and defined_in <= set(kernel_sources())  # physics, profile, control, kernel...
    assert Path(sys.modules["drivers.protocol.vocabulary"].__file__) in kernel_sources()  # the enums they bake in


def test_every_kernel_is_compiled_without_python_division_checks():
    """error_model="numpy": no ZeroDivisionError branch on each division of the hot loop (the
    parameters keep every divisor non-zero); the results are the same bit for bit, ~2 % less CPU
    (benchmarks/unit_speed.py --before)."""
    from plant_sim.model.numba_cache import kernels

    assert {kernel.__name__: kernel.targetoptions.get("error_model") for kernel in kernels()} == \
        {kernel.__name__: "numpy" for kernel in kernels()}
