"""`AXIS_RECORD`: one simulated axis as one numpy record, shared by the numba kernels.

A record holds the physics (position, velocity, bristle state), the firmware
(state machine, profile, controller memory) and that axis' parameters, so the hot
loop touches one contiguous struct per axis and needs no Python objects.
"""

from __future__ import annotations

import enum
from operator import attrgetter

import numpy as np

from drivers.protocol.vocabulary import AxisState, Controller

from .params import StageParams


class EventKind(enum.IntEnum):
    MOVE_DONE = 1  # a, b, c = final counts, settle ticks, fine-tune loops; d = 0 reached, 1 stopped early, 2 aborted (fault)
    FAULT = 2  # a = fault bits
    PUSHED = 3  # a = counts where the hand left it


EVENT_COLUMNS = 7  # kind, axis, tick, a, b, c, d

# Every field of the record: (name, numpy type, its value at power-up). The value is the
# dotted path of a StageParams attribute, or a constant; the physics and the firmware
# state not listed with one start at zero.
AXIS_FIELDS = (
    # physics
    ("x", "f8", 0), ("v", "f8", 0), ("z", "f8", 0),
    ("f_ext", "f8", 0), ("push_ticks", "i8", 0),
    ("resting", "i8", 0), ("u_rest", "f8", 0), ("f_rest", "f8", 0),
    # plant parameters
    ("b", "f8", "motor.accel_per_volt"), ("a_emf", "f8", "motor.emf_rate"), ("mass", "f8", "motor.mass"),
    ("inv_mass", "f8", "motor.inv_mass"),
    ("u_max", "f8", "motor.u_max"),
    ("friction_on", "i8", "friction_enabled"), ("vs", "f8", "friction.vs"), ("inv_vs", "f8", "friction.inv_vs"),
    ("sigma0", "f8", "friction.sigma0"), ("sigma1", "f8", "friction.sigma1"), ("sigma2", "f8", "friction.sigma2"),
    ("sigma1_speed", "f8", "friction.sigma1_speed"), ("bristle_slip", "i8", "friction.bristle_slip"),
    ("substeps", "i8", "substeps"), ("stiff_substeps", "f8", "stiff_substeps"), ("rest_creep", "f8", "rest_creep"),
    ("resolution", "f8", "encoder.resolution"),
    ("hard_limit", "f8", "travel.hard_limit"), ("end_stop", "f8", "travel.end_stop"),
    # firmware state
    ("state", "i8", AxisState.IDLE), ("ctrl", "i8", Controller.SMC_FT), ("faults", "i8", 0),
    ("target", "f8", 0), ("shift", "f8", 0),
    ("p_start", "f8", 0), ("p_dir", "f8", 0), ("p_v0", "f8", 0), ("p_vpk", "f8", 0),
    ("p_t1", "f8", 0), ("p_t2", "f8", 0), ("p_t3", "f8", 0), ("p_acc", "f8", 0),
    ("p_ticks", "i8", 0), ("stopped", "i8", 0), ("ol_volts", "f8", 0), ("ol_ticks", "i8", 0),
    ("yr", "f8", 0), ("vr", "f8", 0), ("ar", "f8", 0),
    ("e_prev", "f8", 0), ("integ", "f8", 0), ("u", "f8", 0), ("sigma", "f8", 0),
    ("enc", "i8", 0), ("enc_prev", "i8", 0), ("still", "i8", 0), ("still_at", "i8", 0),
    ("ft_loops", "i8", 0), ("move_tick", "i8", 0), ("settle_tick", "i8", 0),
    ("hold_error", "i8", 0), ("zero", "i8", 0), ("ref_zero", "f8", 0),
    ("hold_enc", "i8", 0), ("hold_u", "f8", 0),
    ("in_position", "i8", 0),
    # firmware parameters
    ("accel", "f8", "profile.accel"), ("vmax", "f8", "profile.vmax"),
    ("kp", "f8", "pid.kp"), ("ki", "f8", "pid.ki"), ("kd", "f8", "pid.kd"), ("iwin", "f8", "pid.integral_window"),
    ("i_after_still", "i8", "pid.integral_after_still_ticks"), ("i_dead_band", "f8", "pid.integral_dead_band_counts"),
    ("inpos_counts", "i8", "pid.in_position_counts"), ("inpos_ticks", "i8", "pid.in_position_ticks"),
    ("pid_settle_timeout", "i8", "pid.settle_timeout_ticks"),
    ("p1", "f8", "smc.p1"), ("p2", "f8", "smc.p2"), ("mu", "f8", "smc.mu"), ("d", "f8", "smc.d"),
    ("lam", "f8", "smc.velocity_weight"), ("hold_band", "f8", "smc.hold_band_counts"),
    ("settle_ticks", "i8", "firmware.settle_ticks"), ("ft_settle_ticks", "i8", "firmware.fine_tune_settle_ticks"),
    ("still_counts", "i8", "firmware.still_counts"),
    ("ft_counts", "i8", "firmware.fine_tune_threshold_counts"), ("ft_max", "i8", "firmware.fine_tune_max_loops"),
    ("follow_limit", "f8", "firmware.following_error_limit"), ("timeout_ticks", "i8", "firmware.move_timeout_ticks"),
    ("push_counts", "i8", "firmware.push_threshold_counts"),
)

AXIS_RECORD = np.dtype([(name, kind) for name, kind, _ in AXIS_FIELDS])


def new_axes(params: StageParams, n: int) -> np.ndarray:
    """n axes at rest at the centre of travel, drive on, holding 0."""
    axes = np.zeros(n, dtype=AXIS_RECORD)
    for name, _, value in AXIS_FIELDS:
        axes[name] = attrgetter(value)(params) if isinstance(value, str) else value
    return axes
