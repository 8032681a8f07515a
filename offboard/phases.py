"""The daemon's flight phases (offboard/daemon.py describes each) and their codes in the trace."""

from __future__ import annotations

import enum


class Phase(enum.Enum):
    WAIT_HEARTBEAT = "wait_heartbeat"
    WAIT_TELEMETRY = "wait_telemetry"
    PRIME = "prime"
    REQUEST_OFFBOARD = "request_offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    TRACK = "track"
    DESCEND = "descend"
    LAND = "land"
    FAILSAFE = "failsafe"
    DONE = "done"


PHASE_CODES = {p: i for i, p in enumerate(Phase)}
