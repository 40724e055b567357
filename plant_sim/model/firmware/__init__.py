"""The simulated stage's firmware, in one place: `control` (the numba step run every Ts:
profile, controllers, settling, fine tuning, faults), `commands` (which commands it
accepts in which state: BUSY, FAULTED, BEYOND_TRAVEL, parameter ranges, SET_ZERO) and
`profile` (the Fig. 7 speed profile)."""
