"""The offboard contract as an explicit state machine (MAVSDK ``offboard_impl`` style).

    IDLE --setpoint streamed--> PRIMED --request()--> REQUESTED --heartbeat OFFBOARD--> ACTIVE
      ^                           ^  |                   |                               |
      |                           |  +--refused----------+      heartbeat says another   |
      +---------- stop() ---------+--------------------------- mode (not ours) --> LOST

* ``request()`` is refused (OffboardError) unless PRIMED: never ask for OFFBOARD before the
  stream has lasted ``prime_s`` (PX4 wants the signal before the switch).
* ACTIVE is entered only when a heartbeat's custom_mode says OFFBOARD; an ACCEPTED ACK alone
  is not enough (PX4's first DO_SET_MODE ACK is the receiver's, not the commander's).
* ``release()`` is how we leave OFFBOARD ourselves (land, hold): the mode change that follows
  is then expected and does not count as LOST.
* Times are the caller's: ``now`` for wall/monotonic, ``vehicle_s`` for the vehicle's clock.
"""

from __future__ import annotations

import enum
from typing import Optional

from ..px4_modes import OFFBOARD, Px4Mode


class OffboardState(enum.Enum):
    IDLE = "idle"
    PRIMED = "primed"
    REQUESTED = "requested"
    ACTIVE = "active"
    LOST = "lost"
    RELEASED = "released"


class OffboardError(RuntimeError):
    pass


class OffboardStateMachine:
    def __init__(self, prime_s: float = 1.0):
        self.prime_s = prime_s
        self.state = OffboardState.IDLE
        self.stream_start_vehicle_s: Optional[float] = None
        self.lost_to: Optional[Px4Mode] = None

    # ------------------------------------------------------------------ stream
    def setpoint_sent(self, vehicle_s: float) -> None:
        if self.stream_start_vehicle_s is None:
            self.stream_start_vehicle_s = vehicle_s
        if (self.state is OffboardState.IDLE
                and vehicle_s - self.stream_start_vehicle_s >= self.prime_s):
            self.state = OffboardState.PRIMED

    # ------------------------------------------------------------------ mode
    def request(self, now: float) -> None:
        if self.state is not OffboardState.PRIMED:
            raise OffboardError(f"cannot request OFFBOARD in state {self.state.name} "
                                f"(the setpoint stream must run {self.prime_s:g} s first)")
        self.state = OffboardState.REQUESTED

    def refused(self) -> None:
        if self.state is OffboardState.REQUESTED:
            self.state = OffboardState.PRIMED

    def on_mode(self, mode: Optional[Px4Mode]) -> OffboardState:
        """Feed every heartbeat's mode; returns the (possibly new) state."""
        if self.state is OffboardState.REQUESTED and mode == OFFBOARD:
            self.state = OffboardState.ACTIVE
        elif self.state is OffboardState.ACTIVE and mode != OFFBOARD:
            self.state = OffboardState.LOST
            self.lost_to = mode
        return self.state

    def release(self) -> None:
        """We are leaving OFFBOARD ourselves (the next mode change is expected)."""
        self.state = OffboardState.RELEASED

    def stop(self) -> None:
        self.state = OffboardState.IDLE
        self.stream_start_vehicle_s = None
