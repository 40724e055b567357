"""Comparing the results of two runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

KEYS = ["controller", "axis", "index"]
STAGE_BEHAVIOUR = ["target_mm", "encoder_mm", "settle_time_s", "fine_tune_loops", "pass"]


def same_results(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Same stage behaviour; the reference sensor's readings agree within its nm noise
    (AssertionError otherwise)."""
    a, b = a.sort_values(KEYS).reset_index(drop=True), b.sort_values(KEYS).reset_index(drop=True)
    assert a[KEYS + STAGE_BEHAVIOUR].equals(b[KEYS + STAGE_BEHAVIOUR])
    assert np.abs(a["error_um"] - b["error_um"]).max() < 0.02


def rows_written(out: Path) -> int:
    """How many rows the run in folder `out` has written to its results.csv so far."""
    try:
        return max(0, len((Path(out) / "results.csv").read_text().splitlines()) - 1)
    except OSError:
        return 0
