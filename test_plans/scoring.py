"""How the paper scores positioning: errors against the reference sensor, +-2 um tolerance."""

from __future__ import annotations

import numpy as np

TOLERANCE_UM = 2.0


def error_stats(errors_um) -> dict:
    """Table II's columns: n, mean, std, number and percentage within +-2 um."""
    e = np.asarray(errors_um, dtype=float)
    within = int(np.sum(np.abs(e) <= TOLERANCE_UM))
    return {
        "n": int(e.size),
        "mean_um": float(e.mean()) if e.size else float("nan"),
        "std_um": float(e.std()) if e.size else float("nan"),
        "within_2um": within,
        "pct_within_2um": 100.0 * within / e.size if e.size else float("nan"),
    }


def failures(targets_m, errors_um) -> list[dict]:
    """Table III's rows: every target missed by more than +-2 um."""
    return [
        {"target_mm": round(float(t) * 1e3, 4), "error_um": round(float(e), 2)}
        for t, e in zip(targets_m, errors_um)
        if abs(e) > TOLERANCE_UM
    ]
