"""Helpers for testing stagerig itself and for poking at a rig from outside (the way
`can.testing`-style helpers serve python-can's own tests):

- `rig.testing.processes`: `rig` and `plant-sim` as subprocesses (run_rig, start_rig,
  plant_sim_process) and the pid a run recorded for its plant-sim (kill only that one);
- `rig.testing.waiting`: wait_for(condition, timeout), the one way to wait on something;
- `rig.testing.results`: comparing two runs' results;
- `rig.testing.virtual`: an in-process simulated stage on a python-can virtual bus;
- `rig.testing.faults`: fault injectors (CAN fuzz, telemetry fuzz, the e-stop distance);
- `rig.testing.hostile`: the hostile lab (an intruder on the bus, a telemetry
  man-in-the-middle, and the judge of what a `rig run` did under attack).

Only `virtual`, `faults` and `hostile` start a simulator in this process or import it
(and so numba): import them by name. This package imports nothing heavy.
"""

from .processes import ENV, ROOT, plant_sim_process, recorded_plant_sim_pid, run_rig, start_rig, wait_for_rows
from .results import rows_written, same_results
from .waiting import wait_for

__all__ = ["ENV", "ROOT", "plant_sim_process", "recorded_plant_sim_pid", "rows_written", "run_rig", "same_results",
           "start_rig", "wait_for", "wait_for_rows"]
