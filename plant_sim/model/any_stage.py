"""Either simulated stage, the DC one (`Stage`) or the stepper (`StepperStage`): the bench
(server, CAN node, pacing, in-process stage) drives both through the same methods."""

from __future__ import annotations

from typing import TYPE_CHECKING, Union

if TYPE_CHECKING:
    from .stage import Stage
    from .stepper import StepperStage

AnyStage = Union["Stage", "StepperStage"]
