"""Typed events of :class:`offboard.link.session.MavlinkSession`. ``t`` is the ``now`` of the
call that produced the event (seconds, the caller's clock)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from ..px4_modes import Px4Mode

MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                    4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}


@dataclass(frozen=True)
class Event:
    t: float


@dataclass(frozen=True)
class HeartbeatSeen(Event):
    """A HEARTBEAT of the autopilot (every one; ``first`` on the first of the session)."""
    sysid: int
    compid: int
    autopilot: int
    system_status: int
    mode: Optional[Px4Mode]
    armed: bool
    first: bool


@dataclass(frozen=True)
class ModeChanged(Event):
    old: Optional[Px4Mode]
    new: Optional[Px4Mode]


@dataclass(frozen=True)
class Armed(Event):
    pass


@dataclass(frozen=True)
class Disarmed(Event):
    pass


@dataclass(frozen=True)
class CommandResult(Event):
    """The verdict of a command transaction. ``result`` None = no ACK after every retry.
    ``acks`` holds every result received for it (PX4 answers DO_SET_MODE twice)."""
    command: int
    result: Optional[int]
    attempts: int
    acks: tuple[int, ...]

    @property
    def accepted(self) -> bool:
        return self.result == 0

    @property
    def result_name(self) -> str:
        if self.result is None:
            return "NO_ACK (timed out)"
        return MAV_RESULT_NAMES.get(self.result, f"RESULT_{self.result}")


@dataclass(frozen=True)
class StatusText(Event):
    severity: int
    text: str


@dataclass(frozen=True)
class LinkLost(Event):
    silent_s: float


@dataclass(frozen=True)
class LinkRegained(Event):
    pass


@dataclass(frozen=True)
class Message(Event):
    """Any other accepted message from the autopilot's system (telemetry and the rest)."""
    msg: Any
