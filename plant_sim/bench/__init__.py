"""What holds the simulated stage (`plant_sim.model`) to the outside world: the CAN node,
the server and its pacing, the transports and ptys, the `plant-sim` CLI, and `direct`
(the host's API served straight from a Stage, no bus). Light to import: `sim_protocol`
(the rig's lockstep frames) must not pull in numba.
"""
