"""The paper's experiments run on the simulated stage directly (no bus): what the
model is calibrated and checked against (Fig. 9, Tables II-III, Fig. 13).
The rig's test plans run the same experiments through the drivers.
"""

from __future__ import annotations

import numpy as np

from .params import TS, StageParams
from .stage import Stage


def scored_moves(axis: str, controller: str, targets, params=None, seed: int = 0) -> np.ndarray:
    """Move to each target, wait 500 ms after the move ends, error by the reference sensor (um)."""
    stage = Stage(seed=seed, params=params)
    stage.set_controller(axis, controller)
    errors = np.empty(len(targets))
    for i, target in enumerate(targets):
        stage.move_and_wait(axis, float(target))
        stage.run_for(0.5)
        errors[i] = (stage.reference_m(axis) - target) * 1e6
    return errors


def impulse(stage: Stage, axis: str = "X") -> tuple[float, float]:
    """Fig. 9 from rest with the drive off: 12 V for one Ts, then 0 V. (final, peak) in um."""
    stage.open_loop(axis, 0.0, 1)
    stage.run_for(0.2)  # the bristles relax once the holding force is gone
    start = stage.reference_m(axis)
    stage.clear(axis)
    stage.enable_trace(1, 4096)
    stage.open_loop(axis, 12.0, 1)
    stage.run_for(0.15)
    x = (stage.take_trace()[f"{axis}.reference"] - start) * 1e6
    stage.enable_trace(0)
    stage.clear(axis)
    return float(x[-1]), float(x.max())


def fig9(seed: int = 0, params: StageParams | None = None) -> dict:
    params = params or StageParams()
    frictionless = Stage(seed=seed, params=params.with_(friction_enabled=False))
    final_free, _ = impulse(frictionless)
    stage = Stage(seed=seed, params=params)
    finals, peaks = [], []
    for place in np.linspace(-10e-3, 10e-3, 21):  # one shot samples one spot of a rough rod
        stage.move_and_wait("X", float(place))
        final, peak = impulse(stage)
        finals.append(final)
        peaks.append(peak)
    return {"frictionless_final_um": final_free, "friction_final_um": float(np.median(finals)),
            "friction_peak_um": float(np.median(peaks)), "places": len(finals),
            "friction_final_range_um": [float(np.min(finals)), float(np.max(finals))]}


def fig13(controller: str, seed: int = 0, params: StageParams | None = None) -> dict:
    stage = Stage(seed=seed, params=params)
    stage.set_controller("X", controller)
    stage.enable_trace(1, 1 << 16)
    stage.move("X", 20e-3)
    done = stage.run_until_done("X")
    tr = stage.take_trace()
    moving = tr["X.state"] == 1
    err = (tr["X.reference"] - tr["X.profile"])[moving] * 1e6
    speed = np.diff(tr["X.reference"]) / TS
    cruise = (tr["X.profile"][1:] > 5e-3) & (tr["X.profile"][1:] < 15e-3)
    return {"controller": controller, "peak_tracking_error_um": float(np.abs(err).max()),
            "rms_tracking_error_um": float(np.sqrt(np.mean(err ** 2))),
            "speed_ripple_mm_s": float(np.std(speed[cruise]) * 1e3), "settle_time_s": done.settle_time_s}


def direction_of_travel_bias(targets, errors_um, start_m: float = 0.0) -> float:
    """Mean of error x sign of the move that reached each target (um): how far the stage stops
    beyond (+) or short of (-) its target in the direction it was travelling. Table II's mean
    hides it when the moves alternate direction."""
    targets = np.asarray(targets, dtype=float)
    moves = np.diff(np.concatenate([[start_m], targets]))
    return float(np.mean(np.asarray(errors_um) * np.sign(moves)))


def histogram_counts(errors_um, width_um: float = 0.5, edge_um: float = 4.5) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 12's histogram: counts in bins of width_um from -edge_um to +edge_um (outliers in the end bins)."""
    edges = np.arange(-edge_um, edge_um + width_um / 2, width_um)
    return np.histogram(np.clip(errors_um, -edge_um, edge_um), bins=edges)[0], edges
