"""Synthetic telemetry for the tests that feed a reader or a decoder by hand."""

from __future__ import annotations

import numpy as np

from drivers import protocol


def telemetry_columns(ticks) -> dict:
    ticks = np.asarray(ticks, dtype=np.int64)
    n = len(ticks)
    cols = {"tick": ticks}
    for axis in protocol.AXES:
        cols |= {f"{axis}.target": np.zeros(n), f"{axis}.profile": np.zeros(n),
                 f"{axis}.reference": np.minimum(ticks, 10 ** 6) * 1e-9, f"{axis}.encoder": np.zeros(n, np.int64),
                 f"{axis}.voltage": np.zeros(n, np.float32), f"{axis}.sigma": np.zeros(n, np.float32),
                 f"{axis}.state": np.zeros(n, np.uint8)}
    return cols
