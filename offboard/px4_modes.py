"""PX4's flight-mode encoding on the wire, as the companion side reads and writes it.

HEARTBEAT.custom_mode is PX4's ``px4_custom_mode`` union as a little-endian u32: bits 16-23
main_mode, bits 24-31 sub_mode (bits 0-15 reserved, 0). MAV_CMD_DO_SET_MODE carries
param1 = base_mode (must include MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 = main, param3 = sub.
Source: PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``.

This module belongs to the daemon and the log tools. ``plant_sitl`` keeps its own table on
purpose (a bug here must not cancel itself out on both ends of the wire).
"""
from __future__ import annotations

from typing import NamedTuple

# MAV_MODE_FLAG bits of HEARTBEAT.base_mode
MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MODE_FLAG_SAFETY_ARMED = 128

MAV_AUTOPILOT_PX4 = 12

MAIN_MODES = {
    1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
    7: "STABILIZED", 8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION", 11: "ALTITUDE_CRUISE",
}
AUTO_SUB_MODES = {
    1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 7: "RTGS",
    8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF",
    **{10 + i: f"EXTERNAL{i}" for i in range(1, 9)},
}
POSCTL_SUB_MODES = {0: "POSCTL", 1: "ORBIT", 2: "SLOW"}

MAIN_AUTO = 4


class Px4Mode(NamedTuple):
    main: int
    sub: int

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of this mode."""
        if not (0 <= self.main <= 255 and 0 <= self.sub <= 255):
            raise ValueError(f"PX4 main/sub mode must be 0..255, got {self.main}/{self.sub}")
        return (self.main << 16) | (self.sub << 24)

    @property
    def name(self) -> str:
        return mode_name(self.main, self.sub)


OFFBOARD = Px4Mode(6, 0)
HOLD = Px4Mode(4, 3)            # AUTO.LOITER, "Hold" in QGroundControl
LAND = Px4Mode(4, 6)
POSCTL = Px4Mode(3, 0)


def mode_name(main: int, sub: int = 0) -> str:
    """PX4's name for a (main, sub) pair, e.g. ``OFFBOARD``, ``AUTO.LOITER``, ``POSCTL``."""
    base = MAIN_MODES.get(main)
    if base is None:
        return f"UNKNOWN({main}.{sub})"
    if main == MAIN_AUTO:
        return "AUTO." + AUTO_SUB_MODES.get(sub, f"UNKNOWN({sub})")
    if main == 3 and sub:
        return POSCTL_SUB_MODES.get(sub, f"POSCTL({sub})")
    return base


def heartbeat_mode(base_mode: int, custom_mode: int) -> Px4Mode | None:
    """The PX4 mode a heartbeat reports, or None when CUSTOM_MODE_ENABLED is not set
    (MAVSDK then reports UNKNOWN too)."""
    if not base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    custom_mode = int(custom_mode) & 0xFFFFFFFF
    return Px4Mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def heartbeat_armed(base_mode: int) -> bool:
    return bool(base_mode & MODE_FLAG_SAFETY_ARMED)
