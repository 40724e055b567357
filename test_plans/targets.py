"""Target sequences of the paper's tests, in metres. Pure functions: same inputs, same targets."""

from __future__ import annotations

import numpy as np

FIG11_STEP = 80e-6
FIG11_RANGE = 20e-3


def fig11_targets(max_multiple: int = 250) -> np.ndarray:
    """Fig. 11: for k = 1..K, steps of k*80 um from 0 up to +20 mm, down to -20 mm, back to 0.

    Only targets within +-20 mm are visited, so k = 1..250 gives exactly 5684 targets.
    """
    out = []
    for k in range(1, max_multiple + 1):
        n = int(np.floor(FIG11_RANGE / (k * FIG11_STEP) + 1e-9))
        steps = np.concatenate([np.arange(1, n + 1), np.arange(n - 1, -n - 1, -1), np.arange(-n + 1, 1)])
        out.append(steps * k * FIG11_STEP)
    return np.round(np.concatenate(out), 12)


def random_targets(count: int = 1000, seed: int = 0, span: float = 38e-3) -> np.ndarray:
    """Table III: `count` targets uniform in +-span, to the micrometre as the paper lists them."""
    rng = np.random.default_rng([seed, 0x7AB3])
    return np.round(rng.uniform(-span, span, count), 6)
