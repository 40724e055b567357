"""`AXIS_RECORD`: one simulated axis as one numpy record, shared by the numba kernels.

A record holds the physics (position, velocity, bristle state), the firmware
(state machine, profile, controller memory) and that axis' parameters, so the hot
loop touches one contiguous struct per axis and needs no Python objects.
"""

from __future__ import annotations

import enum

import numpy as np

from drivers.protocol.vocabulary import AxisState, Controller

from .params import TS, StageParams


class EventKind(enum.IntEnum):
    MOVE_DONE = 1  # a, b, c = final counts, settle ticks, fine-tune loops; d = 0 reached, 1 stopped early, 2 aborted (fault)
    FAULT = 2  # a = fault bits
    PUSHED = 3  # a = counts where the hand left it


EVENT_COLUMNS = 7  # kind, axis, tick, a, b, c, d

AXIS_RECORD = np.dtype(
    [
        # physics
        ("x", "f8"), ("v", "f8"), ("z", "f8"),
        ("f_ext", "f8"), ("push_ticks", "i8"),
        ("resting", "i8"), ("u_rest", "f8"), ("f_rest", "f8"),
        # plant parameters
        ("b", "f8"), ("a_emf", "f8"), ("mass", "f8"), ("u_max", "f8"),
        ("friction_on", "i8"), ("vs", "f8"),
        ("sigma0", "f8"), ("sigma1", "f8"), ("sigma2", "f8"),
        ("substeps", "i8"), ("resolution", "f8"), ("hard_limit", "f8"), ("end_stop", "f8"),
        # firmware state
        ("state", "i8"), ("ctrl", "i8"), ("faults", "i8"),
        ("target", "f8"), ("shift", "f8"),
        ("p_start", "f8"), ("p_dir", "f8"), ("p_v0", "f8"), ("p_vpk", "f8"),
        ("p_t1", "f8"), ("p_t2", "f8"), ("p_t3", "f8"), ("p_acc", "f8"),
        ("p_ticks", "i8"), ("stopped", "i8"), ("ol_volts", "f8"), ("ol_ticks", "i8"),
        ("yr", "f8"), ("vr", "f8"), ("ar", "f8"),
        ("e_prev", "f8"), ("integ", "f8"), ("u", "f8"), ("sigma", "f8"),
        ("enc", "i8"), ("enc_prev", "i8"), ("still", "i8"), ("still_at", "i8"),
        ("ft_loops", "i8"), ("move_tick", "i8"), ("settle_tick", "i8"),
        ("hold_error", "i8"), ("zero", "i8"), ("ref_zero", "f8"),
        # firmware parameters
        ("accel", "f8"), ("vmax", "f8"),
        ("kp", "f8"), ("ki", "f8"), ("kd", "f8"), ("iwin", "f8"),
        ("p1", "f8"), ("p2", "f8"), ("mu", "f8"), ("d", "f8"), ("lam", "f8"),
        ("settle_ticks", "i8"), ("ft_settle_ticks", "i8"), ("still_counts", "i8"),
        ("in_position", "i8"), ("inpos_counts", "i8"), ("inpos_ticks", "i8"), ("pid_settle_timeout", "i8"), ("ft_counts", "i8"), ("ft_max", "i8"),
        ("follow_limit", "f8"), ("timeout_ticks", "i8"), ("push_counts", "i8"),
    ]
)


def new_axes(params: StageParams, n: int) -> np.ndarray:
    """n axes at rest at the centre of travel, drive on, holding 0."""
    axes = np.zeros(n, dtype=AXIS_RECORD)
    for i in range(n):
        _init_axis(axes[i], params)
    return axes


def _init_axis(rec, params: StageParams) -> None:
    m, f = params.motor, params.friction
    rec["b"] = m.accel_per_volt
    rec["a_emf"] = m.emf_rate
    rec["mass"] = m.mass
    rec["u_max"] = m.u_max
    rec["friction_on"] = 1 if params.friction_enabled else 0
    rec["vs"] = f.vs
    rec["sigma0"], rec["sigma1"], rec["sigma2"] = f.sigma0, f.sigma1, f.sigma2
    rec["substeps"] = params.substeps
    rec["resolution"] = params.encoder.resolution
    rec["hard_limit"] = params.travel.hard_limit
    rec["end_stop"] = params.travel.hard_limit + 2e-3
    rec["state"] = AxisState.IDLE
    rec["ctrl"] = Controller.SMC_FT
    rec["accel"], rec["vmax"] = params.profile.accel, params.profile.vmax
    p = params.pid
    rec["kp"], rec["ki"], rec["kd"], rec["iwin"] = p.kp, p.ki, p.kd, p.integral_window
    rec["inpos_counts"] = p.in_position_counts
    rec["inpos_ticks"] = p.in_position_ticks
    rec["pid_settle_timeout"] = p.settle_timeout_ticks
    s = params.smc
    rec["p1"], rec["p2"], rec["mu"], rec["d"] = s.p1, s.p2, s.mu, s.d
    rec["lam"] = s.velocity_weight
    fw = params.firmware
    rec["settle_ticks"] = fw.settle_ticks
    rec["still_counts"] = fw.still_counts
    rec["ft_settle_ticks"] = fw.fine_tune_settle_ticks
    rec["ft_counts"] = fw.fine_tune_threshold_counts
    rec["ft_max"] = fw.fine_tune_max_loops
    rec["follow_limit"] = fw.following_error_limit
    rec["timeout_ticks"] = int(round(fw.move_timeout / TS))
    rec["push_counts"] = fw.push_threshold_counts
