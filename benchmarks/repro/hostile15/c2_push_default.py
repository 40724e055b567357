"""Claim 2 with default StageParams: an e-stopped stage (drive off) pushed by hand with 1.3838 N
for 0.5 s rests under that force, bristles near their limit; integrated on (same force), it creeps 4.4 nm."""
import numpy as np

from common import Stage, rests
stage = Stage(seed=1)
stage.estop()
stage.push("Y", float(np.linspace(0.5, 3.0, 100)[35]), 0.5)
print(f"seed 1, ESTOP, push Y {float(np.linspace(0.5, 3.0, 100)[35]):.4f} N for 0.5 s, default params")
rests(stage, "Y", 1600)
