"""The simulated stage, in two parts (light to import: neither is loaded here).

- `plant_sim.model`: the stage itself (DC motor, LuGre friction, encoder and the firmware),
  pure and deterministic, numba-fast; no bus, no pty, no wall clock.
- `plant_sim.bench`: what holds the model to the outside world: the CAN node, the server and
  its pacing, the transports (slcan over a pty, socketcan, python-can's virtual bus), the
  telemetry pty, the `plant-sim` CLI, and the no-bus adapter for campaigns (`direct`).
"""
