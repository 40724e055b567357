"""The paper's tests, automated: each plan moves the stage through the drivers only and
scores what it measures against its limits."""

from .impulse import Impulse
from .profile_following import ProfileFollowing
from .random_positions import RandomPositions
from .step_sweep import StepSweep
from .tile_scan import TileScan

PLANS = {plan.name: plan for plan in (StepSweep(), RandomPositions(), ProfileFollowing(), TileScan(), Impulse())}

__all__ = ["PLANS"]
