"""Claim 2, large: a rod without micro-roughness or waviness and no Stribeck drop
(friction.Fs_over_Fc = 1): an open-loop drive at 99.8 % of the friction level rests with its
bristles at 0.998 of their limit, where their tangent stiffness is ~1/500 of sigma0: the linear
estimate (omega^2 = sigma0/m) is ~500x short; integrated on, it creeps 50 nm."""

from common import Stage, StageParams, rests, with_overrides
params = with_overrides(StageParams(), {"friction.coulomb_roughness": 0.0, "friction.stiction_roughness": 0.0,
                                        "friction.waviness_amplitude": 0.0, "friction.harmonic_amplitude": 0.0,
                                        "friction.Fs_over_Fc": 1.0})
stage = Stage(seed=0, params=params)
stage.open_loop("X", 1.8663025229894041, 999_999)
print("seed 0, X, open loop 1.8663 V, flat rod, Fs/Fc = 1")
rests(stage, "X", 1500, n_on=20000)
stage = Stage(seed=0, params=params)
stage.open_loop("X", 1.828868707100016, 999_999)
print("seed 0, X, open loop 1.8289 V")
rests(stage, "X", 1500, n_on=20000)
