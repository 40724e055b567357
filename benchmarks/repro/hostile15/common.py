"""Shared harness: a stage run one way or another (traced at every tick, one sample at a time, or
in one batch), and the test's look at a rest: step the stage a sample at a time and, at each new
rest of an axis, integrate a copy on (same voltage, the friction where it rests) to see how far
it still creeps and whether its count changes."""
from __future__ import annotations

import numpy as np

from plant_sim.model import Stage, StageParams  # noqa: F401  (the scripts take them from here)
from plant_sim.model.kernel import interpolate
from plant_sim.model.overrides import with_overrides  # noqa: F401
from plant_sim.model.physics import physics_step


def make(mode, seed: int, params: StageParams) -> Stage:
    """mode: 'batch' | 'step' | ('trace', decimation, landing)."""
    stage = Stage(seed=seed, params=params)
    if isinstance(mode, tuple):
        stage.enable_trace(mode[1], 1 << 16, landing=mode[2])
    return stage


def run_mode(stage: Stage, mode, n: int) -> list:
    if mode == "step":
        events = []
        for _ in range(n):
            events += stage.run(1)
        return events
    return stage.run(n)


def integrate_on(stage: Stage, i: int, n_on: int):
    axes = stage._axes.copy()
    on, x_rest = axes[i], float(stage._axes[i]["x"])
    friction = [interpolate(stage._maps[i, j], stage._map_x0, stage._map_inv_dx, x_rest) for j in range(3)]
    res = float(on["resolution"])
    enc = int(np.floor(x_rest / res + 0.5))
    path = np.empty(n_on)
    for k in range(n_on):
        physics_step(on, float(on["u"]), *friction)
        path[k] = float(on["x"])
    counts = np.floor(path / res + 0.5)
    changed = np.nonzero(counts != enc)[0]
    return np.abs(path - x_rest).max(), (int(changed[0]) + 1 if len(changed) else 0), int(counts[-1]) - enc


def rests(stage: Stage, axis: str, n_ticks: int, n_on: int = 8000) -> None:
    i = "XY".index(axis)
    rec = stage._axes[i]
    last = None
    for _ in range(n_ticks):
        stage.run(1)
        if rec["resting"] != 1:
            last = None
            continue
        key = (float(rec["x"]), float(rec["u_rest"]))
        if key == last:
            continue
        last = key
        creep, changed_at, dcount = integrate_on(stage, i, n_on)
        fr = [interpolate(stage._maps[i, j], stage._map_x0, stage._map_inv_dx, float(rec["x"])) for j in range(3)]
        load = float(rec["sigma0"] * rec["z"]) / (fr[0] + fr[1])
        print(f"  rest at tick {stage.tick}: x {float(rec['x']) * 1e6:.5f} um, v {float(rec['v']):.2e} m/s, "
              f"u {float(rec['u']):.5f} V, counts {int(rec['enc'])}, bristles at {load:+.4f} of the stiction level: "
              f"integrated on {n_on} samples it creeps {creep * 1e9:.3f} nm"
              + (f", count changes by {dcount} (first at sample {changed_at})" if changed_at else ""))
