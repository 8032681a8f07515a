"""The SITL's command handling: COMMAND_LONG, COMMAND_INT and SET_MODE as PX4's commander,
navigator and mavlink receiver answer them (one COMMAND_ACK each, MAV_RESULT as PX4's).

Each function takes the :class:`plant_sitl.server.SitlServer` (``srv``) first: it decodes the
command's parameters (COMMAND_INT's lat/lon/alt to the same seven floats as COMMAND_LONG's),
checks the target, asks the autopilot and acknowledges on the link the command came in on.
"""

from __future__ import annotations

import math

from . import streams, wire
from .autopilot import ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED, UNSUPPORTED
from .streams import (AUTOPILOT_VERSION, HIGHRES_IMU, HOME_POSITION, ODOMETRY, ONBOARD_RATES_HZ,
                      TIMESYNC)

NAN = float("nan")

STREAMABLE = frozenset(ONBOARD_RATES_HZ) | {HIGHRES_IMU, TIMESYNC, ODOMETRY}
REQUESTABLE = STREAMABLE | {AUTOPILOT_VERSION}

# MAV_CMD
CMD_NAV_RTL, CMD_NAV_LAND, CMD_NAV_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE, CMD_DO_FLIGHTTERMINATION, CMD_DO_REPOSITION = 176, 185, 192
CMD_NAV_LOITER_UNLIM, CMD_DO_ORBIT, CMD_DO_CHANGE_SPEED, CMD_DO_SET_HOME = 17, 34, 178, 179
CMD_DO_PAUSE_CONTINUE, CMD_PREFLIGHT_REBOOT_SHUTDOWN, CMD_MISSION_START = 193, 246, 300
UNSUPPORTED_MAV_FRAME = 19                     # MAV_RESULT
_INT32_MAX = 2147483647
CMD_ARM_DISARM, CMD_GET_HOME_POSITION = 400, 410
CMD_GET_MESSAGE_INTERVAL, CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE = 510, 511, 512
CMD_REQUEST_PROTOCOL_VERSION, CMD_REQUEST_AUTOPILOT_CAPABILITIES = 519, 520
FORCE_MAGIC = 21196
_BROADCAST_OK = {CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_REQUEST_PROTOCOL_VERSION}
_NAV_COMMANDS = frozenset({CMD_DO_REPOSITION, CMD_NAV_LOITER_UNLIM, CMD_DO_ORBIT, CMD_DO_CHANGE_SPEED,
                           CMD_DO_SET_HOME, CMD_DO_PAUSE_CONTINUE, CMD_PREFLIGHT_REBOOT_SHUTDOWN,
                           CMD_MISSION_START})


def _f(x) -> bool:
    return isinstance(x, float) and math.isfinite(x) or isinstance(x, int)


def command_long(srv, link, m) -> None:
    command(srv, link, m, m.command, (m.param1, m.param2, m.param3, m.param4, m.param5,
                                      m.param6, m.param7))


def command_int(srv, link, m) -> None:
    z = float(m.z)
    if m.frame in (3, 6):           # GLOBAL_RELATIVE_ALT(_INT): z above home -> AMSL
        z += srv.ap.home_global()[2]
    command(srv, link, m, m.command, (m.param1, m.param2, m.param3, m.param4,
                                      m.x * 1e-7 if m.x != _INT32_MAX else NAN,
                                      m.y * 1e-7 if m.y != _INT32_MAX else NAN, z),
            frame=m.frame)


def set_mode(srv, link, m) -> None:
    if m.target_system != srv.sysid:
        srv.counters["foreign_target"] += 1
        return
    main, sub = wire.mode_of_custom(m.custom_mode)
    if not m.base_mode & wire.FLAG_CUSTOM:
        result = TEMPORARILY_REJECTED
    else:
        result = srv.ap.set_mode(srv.t_s, wire.mode_from_set_mode(main, sub))
    _ack(srv, link, m, CMD_DO_SET_MODE, result)


def _ack(srv, link, m, command: int, result: int) -> None:
    srv._send(link, link.codec.mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(),
                                                      m.get_srcComponent()))


def command(srv, link, m, cmd: int, p, frame: int | None = None) -> None:
    if not srv._for_me(m, any_system=cmd in _BROADCAST_OK):
        return                                  # PX4 main: no answer at all
    srv.counters["commands"] += 1
    t = srv.t_s
    ap = srv.ap
    if cmd == CMD_ARM_DISARM:
        force = _f(p[1]) and int(round(p[1])) == FORCE_MAGIC
        if p[0] == 1.0:
            result = ap.arm(t, force)
        elif p[0] == 0.0:
            result = ap.disarm(t, force)
        else:
            result = UNSUPPORTED
    elif cmd == CMD_DO_SET_MODE:
        _ack(srv, link, m, cmd, ACCEPTED)          # PX4 main's mavlink receiver, at once
        if not (_f(p[0]) and int(p[0]) & wire.FLAG_CUSTOM):
            result = TEMPORARILY_REJECTED
        else:
            result = ap.set_mode(t, wire.mode_from_set_mode(p[1], p[2]))
    elif cmd == CMD_NAV_LAND:
        result = ap.command_mode(t, wire.LAND)
    elif cmd == CMD_NAV_TAKEOFF:
        alt = p[6] - srv.geo.origin.alt_m if _f(p[6]) else None
        result = ap.takeoff(t, alt)
    elif cmd == CMD_NAV_RTL:
        result = ap.command_mode(t, wire.RTL)
    elif cmd in _NAV_COMMANDS:
        result = _nav_command(srv, link, m, cmd, p, frame)
        if result is None:
            return
    elif cmd == CMD_DO_FLIGHTTERMINATION:
        if _f(p[0]) and p[0] > 0.5 and ap.armed:
            ap._disarm(t, "flight termination")
            result = ACCEPTED
        else:
            result = DENIED
    elif cmd == CMD_SET_MESSAGE_INTERVAL:
        result = _set_interval(srv, link, p[0], p[1])
    elif cmd == CMD_GET_MESSAGE_INTERVAL:
        mid = int(p[0]) if _f(p[0]) else -1
        if mid in STREAMABLE:
            _ack(srv, link, m, cmd, ACCEPTED)
            iv = link.interval_us.get(mid, -1)
            srv._send(link, link.codec.mav.message_interval_encode(mid, iv))
            return
        result = FAILED
    elif cmd in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_GET_HOME_POSITION):
        if cmd == CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if _f(p[0]) else -1
        elif cmd == CMD_GET_HOME_POSITION:
            mid = HOME_POSITION
        else:
            mid = AUTOPILOT_VERSION if p[0] == 1.0 else -1
        if mid in REQUESTABLE:
            link.sent_once.discard(mid)            # a request sends it again
            msg = streams.message(srv, mid, link)
            if msg is not None:
                _ack(srv, link, m, cmd, ACCEPTED)
                srv._send(link, msg)
                return
        result = DENIED
    else:
        srv.counters["unsupported_commands"] += 1
        result = UNSUPPORTED
    _ack(srv, link, m, cmd, result)


def _enu_of(srv, lat, lon, alt_amsl):
    """ENU of a command's position (plant_sitl/geo.py); NaN parts are the vehicle's own."""
    x = srv.vehicle.x
    e, n = x[0], x[1]
    if _f(lat) and _f(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0:
        e, n, _ = srv.ap.proj.enu_from_global(lat, lon, 0.0)
    up = alt_amsl - srv.ap.proj.origin.alt_m if _f(alt_amsl) else x[2]
    return (e, n, up)


def _nav_command(srv, link, m, cmd: int, p, frame: int | None):
    """Commands PX4's commander and navigator fly; returns the MAV_RESULT (None: the
    answer has been sent)."""
    ap = srv.ap
    t = srv.t_s
    if cmd == CMD_DO_REPOSITION:
        # PX4 main takes it as COMMAND_INT in the INT global frames only: MAVSDK 4.1's
        # goto_location sends MAV_FRAME_GLOBAL (0) and is refused as PX4 refuses it
        if frame is not None and frame not in (3, 5, 6):
            return UNSUPPORTED_MAV_FRAME
        if not (_f(p[1]) and int(p[1]) == 1):
            return UNSUPPORTED            # "change mode" not requested, or unknown bits
        yaw = wire.yaw_enu_from_yaw_ned(math.radians(p[3])) if _f(p[3]) else None
        speed = p[0] if _f(p[0]) and p[0] > 0.0 else None
        return ap.reposition(t, _enu_of(srv, p[4], p[5], p[6]), yaw, speed)
    if cmd == CMD_NAV_LOITER_UNLIM:
        return ap.set_mode(t, wire.HOLD)
    if cmd == CMD_DO_CHANGE_SPEED:
        if not _f(p[1]):
            return DENIED
        if p[1] == -1.0:                  # "no change"
            return ACCEPTED
        return ap.change_speed(t, p[1])   # > 0 sets it, -2 (or 0) back to MPC_XY_CRUISE
    if cmd == CMD_DO_SET_HOME:
        if _f(p[0]) and p[0] == 1.0:
            return ap.set_home(srv.vehicle.x[:3])
        if not (_f(p[4]) and _f(p[5]) and _f(p[6])):
            return DENIED
        return ap.set_home(_enu_of(srv, p[4], p[5], p[6]))
    if cmd == CMD_DO_ORBIT:
        centre = _enu_of(srv, p[4], p[5], p[6])
        x = srv.vehicle.x
        radius = p[0] if _f(p[0]) else math.hypot(x[0] - centre[0], x[1] - centre[1])
        radius = max(1.0, min(abs(radius), 1000.0))       # MC_ORBIT_RAD_MAX
        speed = p[1] if _f(p[1]) else 1.0
        return ap.orbit(t, centre, radius, speed)
    if cmd == CMD_DO_PAUSE_CONTINUE:
        return ap.pause_continue(t, p[0]) if _f(p[0]) else DENIED
    if cmd == CMD_MISSION_START:
        return ap.mission_start(t, p[0] if _f(p[0]) else NAN)
    if cmd == CMD_PREFLIGHT_REBOOT_SHUTDOWN:
        if not _f(p[0]) or p[0] == 0.0:
            return ACCEPTED               # nothing asked of the autopilot
        if p[0] != 1.0:
            return UNSUPPORTED            # shutdown / bootloader: not in this SITL
        if ap.armed:
            return DENIED
        _ack(srv, link, m, cmd, ACCEPTED)
        srv.reboot()
        return None
    return UNSUPPORTED


def _set_interval(srv, link, p_id, p_iv) -> int:
    if not (_f(p_id) and _f(p_iv)):
        return FAILED
    mid, iv = int(p_id), int(p_iv)
    if mid not in STREAMABLE:
        return FAILED
    now = srv.clock.t_us
    if iv == -1:
        link.set_interval(mid, None, now)
    elif iv == 0:
        link.set_interval(mid, link.default_interval_us.get(mid), now)
    elif iv > 0:
        link.set_interval(mid, max(iv, srv.clock.dt_us), now)
    else:
        return FAILED
    srv.output.reschedule()
    return ACCEPTED
