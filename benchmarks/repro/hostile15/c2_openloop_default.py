"""Claim 2 with default StageParams: an open-loop drive test (OPEN_LOOP, constant volts) comes to
rest with its bristles loaded near the stiction level; integrated on, it creeps 2.6 nm."""
import numpy as np

from common import Stage, rests
volts = float(np.linspace(0.3, 4.0, 120)[67])   # 2.3832 V
stage = Stage(seed=1)
stage.open_loop("Y", volts, 999_999)
print(f"seed 1, Y, open loop {volts:.4f} V, default params")
rests(stage, "Y", 4000)
