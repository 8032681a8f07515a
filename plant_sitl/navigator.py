"""PX4's navigator and manual flight tasks for the SITL, sans-I/O (time is an argument).

* :class:`MissionRunner` flies AUTO.MISSION as PX4's navigator does (``mission.cpp``,
  ``mission_block.cpp``): NAV_WAYPOINT (reached within the item's acceptance radius, param2,
  or NAV_ACC_RAD horizontally and NAV_MC_ALT_RAD vertically, then param1 seconds of hold),
  NAV_TAKEOFF (vertical climb, reached within NAV_MC_ALT_RAD), NAV_LAND (to the position at
  the current height, then PX4's landing descent; reached when landed), NAV_RETURN_TO_LAUNCH
  (hands over to RTL), NAV_LOITER_UNLIM / NAV_LOITER_TIME, DO_CHANGE_SPEED, DO_SET_HOME,
  DO_JUMP; other DO_/CONDITION items are passed over (nothing to trigger in the SITL). A
  mission started on the ground whose first item is not a take-off climbs vertically first
  to max(MIS_TAKEOFF_ALT, the item's height), as PX4's "vertical take-off" work item. After
  the last item the vehicle holds there (mission complete).
* :func:`fence_breached`: PX4's geofence test on the uploaded polygons and circles (inclusion
  and exclusion); the autopilot applies GF_ACTION.
* Manual control (MANUAL_CONTROL in POSCTL/ALTCTL, QGC's virtual joystick): PX4's stick
  mapping (mavlink_receiver: x, y, r / 1000, throttle z / 1000 * 2 - 1), deadzone and expo
  (MAN_DEADZONE, MPC_XY_MAN_EXPO, MPC_Z_MAN_EXPO, MPC_YAW_EXPO), POSCTL velocity limits
  (MPC_VEL_MANUAL within MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP / DN, MPC_MAN_Y_MAX), ALTCTL tilt
  MPC_MAN_TILT_MAX with the vertical axis on velocity.

Frames: ENU metres (the plant's), headings in the plant's yaw (from east, counter-clockwise).
Parameters are read by PX4 name with PX4's SIH defaults where the SITL does not serve them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from . import mission as mp
from .geo import LocalGeo

# The parameters read here are PX4's, from the SITL's table (plant_sitl/params.py: wired).
# The stick expo: PX4's MPC_XY_MAN_EXPO / MPC_Z_MAN_EXPO / MPC_YAW_EXPO default (0.6); PX4
# main's parameter set (data/px4_params_sihsim_quadx.csv) has none of them, so neither does
# the SITL's.
STICK_EXPO = 0.6


# MISSION_STATE (MISSION_CURRENT.mission_state)
MS_NO_MISSION, MS_NOT_STARTED, MS_ACTIVE, MS_PAUSED, MS_COMPLETE = 1, 2, 3, 4, 5


class Target(NamedTuple):
    pos_enu_m: tuple
    yaw_enu_rad: float | None


def item_target(item: mp.Item, proj: LocalGeo, home_alt_m: float, here_enu) -> Target:
    """The ENU position of a global-frame item (lat/lon 0/0 = here, as PX4 takes an item
    without a position; relative altitudes are above home)."""
    if item.x == 0 and item.y == 0:
        e, n = here_enu[0], here_enu[1]
    else:
        n, e = proj.project(item.lat_deg, item.lon_deg)
    alt = item.z + (home_alt_m if item.frame in mp.RELATIVE_FRAMES else 0.0)
    if not math.isfinite(alt):
        up = here_enu[2]
    else:
        up = alt - proj.origin.alt_m
    yaw = None
    if item.command in (mp.NAV_WAYPOINT, mp.NAV_TAKEOFF, mp.NAV_LAND, mp.NAV_LOITER_UNLIM) \
            and math.isfinite(item.param4):
        yaw = (0.5 * math.pi - math.radians(item.param4) + math.pi) % (2 * math.pi) - math.pi
    return Target((e, n, up), yaw)


class MissionRunner:
    """Which item is flown and where it stands; the autopilot moves the vehicle."""

    def __init__(self):
        self.seq = 0                     # current item
        self.reached = -1                # last reached item (-1: none)
        self.started = False
        self.finished = False
        self.phase = None                # per item: "climb", "fly", "hold", "descend"
        self.jumps: dict[int, int] = {}  # DO_JUMP seq -> jumps done
        self.reached_events: list[int] = []

    def reset(self, seq: int = 0) -> None:
        self.set_current(seq)
        self.reached = -1
        self.started = False
        self.jumps.clear()

    def set_current(self, seq: int) -> None:
        self.seq = seq
        self.finished = False
        self.phase = None

    def item_reached(self, n_items: int) -> None:
        """The current item is reached (MISSION_ITEM_REACHED): on to the next, or finished."""
        self.reached = self.seq
        self.reached_events.append(self.seq)
        self.seq += 1
        self.phase = None
        if self.seq >= n_items:
            self.seq = n_items - 1
            self.finished = True

    def state(self, n_items: int, in_mission: bool, in_hold: bool) -> int:
        if n_items == 0:
            return MS_NO_MISSION
        if self.finished:
            return MS_COMPLETE
        if self.reached < 0 and not self.started:
            return MS_NOT_STARTED
        if in_mission:
            return MS_ACTIVE
        return MS_PAUSED if in_hold else MS_NOT_STARTED


def acceptance_radius(item: mp.Item, p: dict) -> float:
    r = item.param2
    return r if math.isfinite(r) and r > 0.0 else p["NAV_ACC_RAD"]


# ------------------------------------------------------------------ geofence

def _inside_polygon(pt, poly) -> bool:
    x, y = pt
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < xc:
                inside = not inside
    return inside


def fence_shapes(items: list[mp.Item], proj: LocalGeo) -> list[tuple]:
    """(kind, inclusion, geometry) of the fence items: polygons as lists of (north, east),
    circles as ((north, east), radius)."""
    shapes = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (mp.FENCE_POLY_IN, mp.FENCE_POLY_OUT):
            n = max(3, int(it.param1 + 0.5))
            verts = [proj.project(v.lat_deg, v.lon_deg) for v in items[i:i + n]]
            shapes.append(("polygon", it.command == mp.FENCE_POLY_IN, verts))
            i += n
        elif it.command in (mp.FENCE_CIRCLE_IN, mp.FENCE_CIRCLE_OUT):
            shapes.append(("circle", it.command == mp.FENCE_CIRCLE_IN,
                           (proj.project(it.lat_deg, it.lon_deg), float(it.param1))))
            i += 1
        else:
            i += 1
    return shapes


def fence_breached(shapes: list[tuple], north_m: float, east_m: float) -> bool:
    """PX4's Geofence::isInsidePolygonOrCircle: outside every inclusion shape (when there is
    one) or inside any exclusion shape is a breach."""
    pt = (north_m, east_m)
    any_incl = False
    in_incl = False
    for kind, incl, geom in shapes:
        if kind == "polygon":
            inside = _inside_polygon(pt, geom)
        else:
            (cn, ce), r = geom
            inside = math.hypot(north_m - cn, east_m - ce) <= r
        if incl:
            any_incl = True
            in_incl = in_incl or inside
        elif inside:
            return True
    return any_incl and not in_incl


# ------------------------------------------------------------------ manual control

class Sticks(NamedTuple):
    """PX4's manual_control_setpoint, each in [-1, 1]: pitch (forward +), roll (right +),
    throttle (up +, 0 = centre), yaw (clockwise +)."""
    pitch: float
    roll: float
    throttle: float
    yaw: float


def sticks_from_manual_control(x: int, y: int, z: int, r: int) -> Sticks:
    """PX4's mavlink_receiver: x, y, r / 1000; z in 0..1000 -> throttle z / 1000 * 2 - 1."""
    c = lambda v: max(-1.0, min(1.0, v))   # noqa: E731
    return Sticks(c(x / 1000.0), c(y / 1000.0), c(z / 1000.0 * 2.0 - 1.0), c(r / 1000.0))


def expo_deadzone(value: float, expo: float, deadzone: float) -> float:
    """PX4 mathlib ``expo_deadzone``: the deadzone removed and rescaled, then expo."""
    v = max(-1.0, min(1.0, value))
    dz = max(0.0, min(0.99, deadzone))
    if abs(v) <= dz:
        v = 0.0
    else:
        v = (v - math.copysign(dz, v)) / (1.0 - dz)
    e = max(0.0, min(1.0, expo))
    return (1.0 - e) * v + e * v * v * v


def _stick_setpoints(st: Sticks, p: dict) -> tuple[float, float, float, float]:
    """The sticks after PX4's deadzone and expo: (forward, right, climb rate m/s, yaw rate
    rad/s counter-clockwise); the throttle stick commands the climb rate in POSCTL and ALTCTL."""
    dz = p["MAN_DEADZONE"]
    thr = expo_deadzone(st.throttle, STICK_EXPO, dz)
    vup = thr * (p["MPC_Z_VEL_MAX_UP"] if thr > 0.0 else p["MPC_Z_VEL_MAX_DN"])
    yaw_rate = -math.radians(p["MPC_MAN_Y_MAX"]) * expo_deadzone(st.yaw, STICK_EXPO, dz)
    return (expo_deadzone(st.pitch, STICK_EXPO, dz), expo_deadzone(st.roll, STICK_EXPO, dz),
            vup, yaw_rate)


def posctl_velocity(st: Sticks, yaw_enu_rad: float, p: dict) -> tuple[tuple, float]:
    """POSCTL: (velocity ENU m/s, yaw rate rad/s, counter-clockwise) of the sticks."""
    fwd, right, vup, yaw_rate = _stick_setpoints(st, p)
    n = math.hypot(fwd, right)
    if n > 1.0:
        fwd, right = fwd / n, right / n
    vmax = min(p["MPC_VEL_MANUAL"], p["MPC_XY_VEL_MAX"])
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    # body forward = (c, s), body right = (s, -c) in ENU
    ve = vmax * (fwd * c + right * s)
    vn = vmax * (fwd * s - right * c)
    return (ve, vn, vup), yaw_rate


def altctl_attitude(st: Sticks, yaw_enu_rad: float, vz_enu_m_s: float, hover_thrust_n: float,
                    p: dict) -> tuple[float, float, float, float]:
    """ALTCTL: (roll, pitch, thrust_n, yaw rate) in the plant's frame (ZYX about FLU: theta > 0
    tilts the nose down and accelerates forward, phi > 0 accelerates to the right) of the
    sticks: tilt up to MPC_MAN_TILT_MAX; the throttle stick commands a climb rate as in POSCTL,
    held with PX4's MPC_Z_VEL_P_ACC on the hover thrust."""
    fwd, right, vup, yaw_rate = _stick_setpoints(st, p)
    tmax = math.radians(p["MPC_MAN_TILT_MAX"])
    roll = right * tmax
    pitch = fwd * tmax
    acc_up = p["MPC_Z_VEL_P_ACC"] * (vup - vz_enu_m_s)
    tilt = max(0.2, math.cos(roll) * math.cos(pitch))
    thrust_n = max(0.0, hover_thrust_n * (1.0 + acc_up / 9.81) / tilt)
    return roll, pitch, thrust_n, yaw_rate
