"""What the rig raises (a plan's bad option is test_plans.OptionError: exit 2 too). Every error is a RigError and carries the code `rig` exits with
(rig/cli.py maps by class); the drivers' errors (drivers.errors.StageError: a timeout, a
fault, a gap in the telemetry...) exit 3 as the stage's.

    RigError
    ├── BadInput                exit 2: what the user gave cannot be used
    │   ├── StationError        a station file
    │   ├── RunDirectoryError   a run folder or one of its files
    │   ├── CampaignError       a campaign spec or folder (rig.campaign)
    │   ├── CompareError        runs that cannot be compared (rig.compare)
    │   ├── WrongStage          the stage on the bus refused the run's controller: it is another kind of stage
    │   ├── SettingRefused      the stage refused a gain or the profile the run sends before its plan
    │   └── BeyondTravel        a plan's target lies beyond the stage's travel
    ├── RunError                exit 3: the run cannot go on, the station or the stage failed
    │   ├── StationUnreachable  the CAN adapter or the telemetry port could not be opened
    │   └── RecordingFailed     the Rerun recording could not start (a viewer to spawn, a port to serve on;
    │                           exit 2 if Rerun refused the address given)
    ├── SimulatorError          exit 3: the simulated stage could not be used
    │   ├── SimulatorNotStarted plant-sim did not come up (or its channel is taken): nothing measured
    │   └── StageFrozen         plant-sim was alive but stopped answering (the rig killed it)
    └── StageDied               exit 3: the stage went away in the middle of a run

An OSError of a full, read-only or failing disk (failed_write) is exit 3 too, one line: the machine's.
"""

from __future__ import annotations

import errno

import can

EXIT_USAGE, EXIT_STAGE = 2, 3


class RigError(Exception):
    exit_code = EXIT_STAGE


class BadInput(RigError, ValueError):
    """Something the user gave (a file, a folder, an option) that the rig cannot use."""

    exit_code = EXIT_USAGE


class StationError(BadInput):
    """A station file the rig cannot use."""


class RunDirectoryError(BadInput):
    """A run folder (or one of its files) the rig cannot use or trust."""


class WrongStage(BadInput):
    """The stage is not the one the run asks for: it refused the run's controller, being of
    another kind than the station says (a hand-started plant-sim --stage stepper behind a DC
    station, say), or a hand-started plant-sim draws its stage from another seed than the
    run's. Nothing was measured."""


class SettingRefused(BadInput):
    """The stage refused a setting of the run (a gain or the profile, sent before the plan: nothing was
    measured with it). A resume would send it again: the run needs other settings, not another try."""


class BeyondTravel(BadInput):
    """A plan's target lies beyond the stage's travel (the driver refused it before sending it): the
    plan's options do not fit this stage, and a resume would meet the same target."""


class RunError(RigError):
    """The run cannot go on: the station or the stage failed."""


class StationUnreachable(RunError):
    """The CAN adapter or the telemetry port could not be opened."""


class RecordingFailed(RunError):
    """The Rerun recording could not start streaming, before anything was measured: exit 3 when the
    machine or the viewer failed (no viewer to spawn, the port to serve on taken after the rig
    checked it), exit 2 (`users=True`) when Rerun refused the address the user gave."""

    def __init__(self, message: str, users: bool = False):
        super().__init__(message)
        self.exit_code = EXIT_USAGE if users else EXIT_STAGE


class SimulatorError(RigError):
    """The simulated stage (a plant-sim process) could not be started or used."""


class SimulatorNotStarted(SimulatorError):
    """plant-sim did not come up (it refused, exited, said something else, or its vcan channel is held):
    nothing was measured."""


class StageFrozen(SimulatorError):
    """The plant-sim process was alive but stopped answering; the rig's clean-up killed it."""


class StageDied(RigError):
    """The stage (the plant-sim process) went away in the middle of a run."""


MACHINE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO)  # the disk is full, read-only or failing


def failed_write(err: BaseException | None) -> OSError | None:
    """The full disk (or quota, read-only or failing disk) behind `err`, if that is what stopped
    it: a trace writer that fails on the CAN side reaches the run as the bus's error. Exit 3, the
    machine's, not the stage's verdict nor the user's input."""
    for _ in range(8):
        if err is None or isinstance(err, can.CanError):  # (an adapter's read or write failed: the bus's, not a disk's)
            return None
        if isinstance(err, OSError) and err.errno in MACHINE_ERRNOS:
            return err
        err = err.__cause__ or err.__context__
    return None


__all__ = ["EXIT_STAGE", "EXIT_USAGE", "failed_write", "BadInput", "RecordingFailed", "RigError", "RunDirectoryError", "RunError",
           "SettingRefused", "SimulatorError", "StageDied", "StageFrozen", "StationError", "StationUnreachable", "WrongStage"]
