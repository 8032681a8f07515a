"""Sans-I/O MAVLink session of the companion side (aioquic style): bytes and times in,
bytes and typed events out; no socket, no clock. See :mod:`.session` and :mod:`.offboard_state`.
"""

from .events import (Armed, CommandResult, Disarmed, Event, HeartbeatSeen, LinkLost,
                     LinkRegained, Message, ModeChanged, StatusText)
from .offboard_state import OffboardError, OffboardState, OffboardStateMachine
from .session import MavlinkSession, SessionConfig

__all__ = ["Armed", "CommandResult", "Disarmed", "Event", "HeartbeatSeen", "LinkLost",
           "LinkRegained", "Message", "ModeChanged", "StatusText", "MavlinkSession",
           "SessionConfig", "OffboardError", "OffboardState", "OffboardStateMachine"]
