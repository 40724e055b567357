"""How the paper scores positioning: errors against the reference sensor, within +- a tolerance
(the paper's 2 um unless the run sets tolerance_um; rows, statistics and verdict use the same)."""

from __future__ import annotations

import numpy as np

TOLERANCE_UM = 2.0


def error_stats(errors_um, tolerance_um: float = TOLERANCE_UM) -> dict:
    """Table II's columns: n, mean, std, number and percentage within +-tolerance_um (which it
    also gives: the paper's 2 um unless the run set another)."""
    e = np.asarray(errors_um, dtype=float)
    within = int(np.sum(np.abs(e) <= tolerance_um))
    return {
        "n": int(e.size),
        "mean_um": float(e.mean()) if e.size else float("nan"),
        "std_um": float(e.std()) if e.size else float("nan"),
        "within_tol": within,
        "pct_within_tol": 100.0 * within / e.size if e.size else float("nan"),
        "tolerance_um": float(tolerance_um),
    }


def failures(targets_m, errors_um, tolerance_um: float = TOLERANCE_UM) -> list[dict]:
    """Table III's rows: every target missed by more than +-tolerance."""
    return [
        {"target_mm": round(float(t) * 1e3, 4), "error_um": round(float(e), 2)}
        for t, e in zip(targets_m, errors_um)
        if abs(e) > tolerance_um
    ]
