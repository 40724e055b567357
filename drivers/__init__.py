"""Host drivers for the stage: its CAN protocol (drivers.protocol), a blocking client on
any python-can bus, and the UART telemetry (one history of frames and its queries, filled
from a serial port). They know nothing of the simulator."""

from .client import SOFT_LIMIT_M, StageClient
from .errors import CommandRejected, ForeignCommand, ForeignNode, MoveStopped, ProtocolError, StageError, StageFault, StageTimeout, TargetOutOfRange, TelemetryGap, TelemetryTimeout, TelemetryUntrusted
from .protocol import AxisState, ErrorCode, Fault
from .protocol.telemetry import TelemetryCounters
from .results import AxisStatus, MoveResult
from .telemetry import TelemetryHistory, TelemetryReader

__all__ = [
    "AxisState", "AxisStatus", "CommandRejected", "ErrorCode", "ForeignCommand", "Fault", "ForeignNode", "MoveResult", "MoveStopped", "ProtocolError",
    "SOFT_LIMIT_M", "StageClient", "StageError", "StageFault", "StageTimeout", "TargetOutOfRange",
    "TelemetryCounters", "TelemetryGap", "TelemetryHistory", "TelemetryReader", "TelemetryTimeout",
    "TelemetryUntrusted",
]
