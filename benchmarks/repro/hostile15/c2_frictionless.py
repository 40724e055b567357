"""C3: on a frictionless stage a drive of a few tens of nV was 'at rest' after one sample (|v| < 1 nm/s and
|accel| < 1 um/s^2), although it accelerates toward b*u/a_emf (6 nm/s here) and drifts across counts."""
from common import Stage, StageParams

params = StageParams().with_(friction_enabled=False)
volts = 5e-8
stage = Stage(seed=0, params=params)
stage.open_loop("X", volts, 999_999)
print(f"frictionless, X, open loop {volts:g} V (b*u = {volts * params.motor.accel_per_volt:.2e} m/s^2)")
stage.run(980_000)
print(f"  after 96 s: x = {stage.true_position_m('X') * 1e9:.1f} nm, counts {stage.encoder_counts('X')}, "
      f"resting {int(stage._axes[0]['resting'])} (before: x 0 nm, counts 0, resting 1)")
