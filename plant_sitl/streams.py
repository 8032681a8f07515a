"""The streams the SITL sends on each link, at genuine PX4's rates, and the builder of every
message they carry (:func:`message`; the GPS, estimator, actuator and mission-status messages
in :func:`build`).

Where the sets come from:

* offboard/API link (MAVLINK_MODE_ONBOARD): counted per message id in the shared recording of
  genuine PX4 main (``shared/data/px4-tlogs/px4_sih_sitl_offboard_attitude.tlog``, messages
  per vehicle second; the daemon flights in ``shared/data/px4-sih/`` agree), the
  configured rates of PX4's ``mavlink_main.cpp`` ``configure_streams_to_default`` where the
  recording shows a stream at its configured rate;
* GCS link (MAVLINK_MODE_NORMAL): PX4's normal-mode set from the same function, with what
  ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`` raises on the SITL's GCS link (LOCAL /
  GLOBAL position, ATTITUDE(+_QUATERNION), ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED,
  SERVO_OUTPUT_RAW_0 to 50 Hz), for the messages the SITL implements.

PX4 sends some of them only when it has something to say: GPS_GLOBAL_ORIGIN when the
origin is set or changes (once in the recording; ``REQUEST_MESSAGE`` sends it again),
POSITION_TARGET_GLOBAL_INT while the navigator flies a position setpoint (Hold, take-off,
land, RTL; not in OFFBOARD). Their builders return None when there is nothing to send.
MISSION_CURRENT is not a stream in PX4 (its mission manager sends it at 1 Hz on every
link, and at once when the current item changes); the SITL schedules it as one here, the one
source of it (the server sends the same message at once on a change): the mission's current
item, its length and MISSION_STATE (plant_sitl/navigator.py), mission_mode 1 in the
navigator's own auto modes (RTL, land, mission), 2 otherwise. With no mission it says what PX4
main says with none: seq 0, total 65535, MISSION_STATE_NO_MISSION.

Not sent (PX4 sends them, the SITL has nothing behind them): DISTANCE_SENSOR,
OPEN_DRONE_ID_*, LINK_NODE_STATUS, TIME_ESTIMATE_TO_TARGET, EVENT /
CURRENT_EVENT_SEQUENCE (STATUSTEXT instead), RC_CHANNELS, ESC_*, GPS2_RAW.

Every position the global messages carry goes through :mod:`plant_sitl.geo` about
GPS_GLOBAL_ORIGIN = the configured home (the local NED origin), so GLOBAL_POSITION_INT,
GPS_RAW_INT and LOCAL_POSITION_NED agree to the telemetry sample they are built from.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M
from pymavlink.dialects.v20 import development as D

from . import wire
from .identity import CAPABILITIES, FLIGHT_SW_VERSION

NAN = float("nan")

# message ids (PX4's stream names in the comments where they differ)
HEARTBEAT, SYS_STATUS, SYSTEM_TIME, PING = 0, 1, 2, 4
GPS_RAW_INT, SCALED_PRESSURE = 24, 29
ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT = 30, 31, 32, 33
SERVO_OUTPUT_RAW = 36                                   # SERVO_OUTPUT_RAW_0
MISSION_CURRENT, GPS_GLOBAL_ORIGIN = 42, 49
VFR_HUD, ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED, POSITION_TARGET_GLOBAL_INT = 74, 83, 85, 87
HIGHRES_IMU, TIMESYNC, ALTITUDE, BATTERY_STATUS = 105, 111, 141, 147
AUTOPILOT_VERSION, ESTIMATOR_STATUS, VIBRATION = 148, 230, 241
HOME_POSITION, EXTENDED_SYS_STATE, ODOMETRY, CURRENT_MODE = 242, 245, 331, 436

# MAVLINK_MODE_ONBOARD, Hz. GPS_RAW_INT is "unlimited" in PX4 (every GPS fix): SIH's GPS
# gives 8 fixes a second in the recording (8.05 per vehicle second), so 8 Hz here.
ONBOARD_RATES_HZ = {
    HEARTBEAT: 1.0, SYS_STATUS: 5.0, SYSTEM_TIME: 1.0, PING: 1.0, ATTITUDE: 100.0,
    ATTITUDE_QUATERNION: 50.0, LOCAL_POSITION_NED: 30.0, GLOBAL_POSITION_INT: 50.0,
    VFR_HUD: 10.0, ATTITUDE_TARGET: 10.0, POSITION_TARGET_LOCAL_NED: 10.0, HIGHRES_IMU: 50.0,
    TIMESYNC: 10.0, ALTITUDE: 10.0, BATTERY_STATUS: 0.5, HOME_POSITION: 0.5,
    EXTENDED_SYS_STATE: 5.0, ODOMETRY: 30.0,
    GPS_RAW_INT: 8.0, ESTIMATOR_STATUS: 1.0, SERVO_OUTPUT_RAW: 10.0, SCALED_PRESSURE: 1.0,
    VIBRATION: 0.5, MISSION_CURRENT: 1.0, POSITION_TARGET_GLOBAL_INT: 10.0,
    GPS_GLOBAL_ORIGIN: 1.0, CURRENT_MODE: 0.5,
}
# MAVLINK_MODE_NORMAL (+ px4-rc.mavlink's raises to 50 Hz), Hz
GCS_RATES_HZ = {
    HEARTBEAT: 1.0, SYS_STATUS: 1.0, ATTITUDE: 50.0, ATTITUDE_QUATERNION: 50.0,
    LOCAL_POSITION_NED: 50.0, GLOBAL_POSITION_INT: 50.0, VFR_HUD: 4.0, ATTITUDE_TARGET: 50.0,
    POSITION_TARGET_LOCAL_NED: 50.0, ALTITUDE: 1.0, BATTERY_STATUS: 0.5, HOME_POSITION: 0.5,
    EXTENDED_SYS_STATE: 1.0, PING: 0.1,
    GPS_RAW_INT: 1.0, ESTIMATOR_STATUS: 0.5, SERVO_OUTPUT_RAW: 50.0, VIBRATION: 0.1,
    MISSION_CURRENT: 1.0, POSITION_TARGET_GLOBAL_INT: 1.0, GPS_GLOBAL_ORIGIN: 0.1,
    CURRENT_MODE: 0.5,
}
# builders that may have nothing to send (return None)
WHEN_AVAILABLE = frozenset({GPS_GLOBAL_ORIGIN, POSITION_TARGET_GLOBAL_INT})

# GPS_RAW_INT as SIH's simulated receiver reports it in the recording
GPS_FIX_3D = 3
GPS_SATELLITES = 10
GPS_EPH_CM, GPS_EPV_CM = 70, 110                        # HDOP, VDOP x 100
GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MM_S = 900, 1780, 400
# ESTIMATOR_STATUS.flags of PX4's EKF with GPS, settled (895 in the recording): attitude,
# velocity horiz/vert, position horiz rel/abs, vert abs/AGL, predicted horiz rel/abs
EKF_FLAGS = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 256 | 512
PWM_DISARMED, PWM_MIN, PWM_MAX = 900, 1000, 2000        # PWM_MAIN_DIS / MIN / MAX
# CURRENT_MODE.standard_mode (MAV_STANDARD_MODE) of PX4's nav states; others 0 NON_STANDARD
STANDARD_MODE = {wire.POSCTL: 1, wire.ALTCTL: 4, wire.RTL: 5, wire.MISSION: 6,
                 wire.LAND: 7, wire.TAKEOFF: 8}


def pressure_hpa(alt_amsl_m: float) -> float:
    """The barometric pressure of the standard atmosphere at an altitude (PX4's SIH baro)."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def temperature_cdeg(alt_amsl_m: float) -> int:
    """ISA temperature, centi-degrees Celsius (11.82 C at PX4 SITL's 488 m: the recording)."""
    return int(round((15.0 - 0.0065 * alt_amsl_m) * 100.0))


def mission_mode(nav_state) -> int:
    return 1 if nav_state in (wire.RTL, wire.LAND, wire.MISSION) else 2


# SYS_STATUS sensor bits as a genuine PX4 SIH reports them (../shared/data/px4-sih/
# daemon_helix_default/flight.tlog: present 0x300402f, enabled 0x301402f, health 0x1320c83f
# throughout): PX4 sets the pre-arm check (0x10000000, MAVSDK's health.is_armable) in the
# health field alone, while its arming checks pass
_PRESENT, _ENABLED, _HEALTH = 0x0300402F, 0x0301402F, 0x0320C83F
_PREARM = 0x10000000
_EARTH_FIELD_NED_GAUSS = (0.21, 0.015, 0.43)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
_NAN21 = (float("nan"),) * 21


def message(srv, mid: int, link):
    """The message ``mid`` for ``link`` of the SITL server ``srv`` now: (class, field values),
    a pymavlink message, or None (nothing to send); the GPS, estimator, actuator and mission
    messages from :func:`build`."""
    mav = link.codec.mav
    us = srv.clock.t_us
    ms = us // 1000                                 # clock.time_boot_ms, without a second read
    ap = srv.ap
    if mid == HEARTBEAT:
        mode = ap.nav_state
        return (M.MAVLink_heartbeat_message,
                (2, 12, wire.base_mode_of(mode, ap.armed, ap.sp is not None),
                 wire.custom_mode_of(mode), ap.system_status(srv.t_s), 3))
    if mid == SYS_STATUS:
        health = _HEALTH | (_PREARM if ap.arming_check(srv.t_s) is None else 0)
        return (M.MAVLink_sys_status_message, (_PRESENT, _ENABLED, health,
                                               150, 16200, -1, 100, 0, 0, 0, 0, 0, 0))
    if mid == SYSTEM_TIME:
        return (M.MAVLink_system_time_message, (srv.unix_epoch_us + us, ms))
    if mid == PING:
        srv.ping_seq = (srv.ping_seq + 1) & 0xFFFFFFFF
        return (M.MAVLink_ping_message, (us, srv.ping_seq, 0, 0))
    if mid == TIMESYNC:
        return (M.MAVLink_timesync_message, (0, us * 1000))
    if mid == BATTERY_STATUS:
        return mav.battery_status_encode(0, 1, 3, 2500, [4050, 4050, 4050, 4050] + [65535] * 6,
                                         -1, -1, -1, 100)
    if mid == HOME_POSITION:
        lat, lon, alt = srv.ap.home_global()
        he = srv.ap.home_enu
        return mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                        int(round(alt * 1000)), he[1], he[0], -he[2],
                                        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
    if mid == EXTENDED_SYS_STATE:
        return (M.MAVLink_extended_sys_state_message, (0, ap.landed_state()))
    if mid == ATTITUDE_TARGET:
        c = srv.vehicle.att_cmd
        q = wire.q_ned_frd_from_euler_enu(c.roll_rad, c.pitch_rad, c.yaw_rad)
        thr = wire.norm_from_thrust_n(c.thrust_n, srv.cfg.plant)
        return (M.MAVLink_attitude_target_message,
                (ms, 0b111, q, 0.0, 0.0, -c.yaw_rate_rad_s, thr))
    if mid == POSITION_TARGET_LOCAL_NED:
        r = srv.vehicle.pos_ref
        if srv.vehicle.source == "position" and r is not None:
            p = wire.ned_from_enu(r.pos_enu_m)
            vv = wire.ned_from_enu(r.vel_enu_m_s)
            return (M.MAVLink_position_target_local_ned_message,
                    (ms, 1, 0b0000_1001_1100_0000, p[0], p[1], p[2], vv[0], vv[1], vv[2],
                     NAN, NAN, NAN, wire.yaw_ned_from_yaw_enu(r.yaw_rad), NAN))
        return (M.MAVLink_position_target_local_ned_message,
                (ms, 1, 0x0DFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN))
    s = srv.snapshot()
    if mid == ATTITUDE:
        r, p, y = s.euler_ned
        w = s.rates_frd
        return (M.MAVLink_attitude_message, (ms, r, p, y, w[0], w[1], w[2]))
    if mid == ATTITUDE_QUATERNION:
        w = s.rates_frd
        q = s.q_ned_frd
        return (M.MAVLink_attitude_quaternion_message,
                (ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], _ZERO4))
    if mid == LOCAL_POSITION_NED:
        p, v = s.pos_ned, s.vel_ned
        return (M.MAVLink_local_position_ned_message, (ms, p[0], p[1], p[2], v[0], v[1], v[2]))
    if mid == GLOBAL_POSITION_INT:
        lat, lon, alt = srv.geo.global_int_from_ned(s.pos_ned)
        v = s.vel_ned
        hdg = int(round(math.degrees(s.euler_ned[2]) * 100.0)) % 36000
        return (M.MAVLink_global_position_int_message,
                (ms, lat, lon, int(round(alt * 1000)), int(round(-s.pos_ned[2] * 1000)),
                 int(round(v[0] * 100)), int(round(v[1] * 100)), int(round(v[2] * 100)), hdg))
    if mid == VFR_HUD:
        v = s.vel_ned
        hdg = int(round(math.degrees(s.euler_ned[2]))) % 360
        thr = wire.norm_from_thrust_n(srv.vehicle.u[0], srv.cfg.plant)
        return (M.MAVLink_vfr_hud_message,
                (math.hypot(v[0], v[1]), math.hypot(v[0], v[1]), hdg,
                 int(round(100 * max(0.0, min(1.0, thr)))),
                 srv.geo.origin.alt_m - s.pos_ned[2], -v[2]))
    if mid == HIGHRES_IMU:
        a, w = s.acc_frd, s.rates_frd
        mag = wire.qrot(wire.qconj(s.q_ned_frd), _EARTH_FIELD_NED_GAUSS)
        alt = srv.geo.origin.alt_m - s.pos_ned[2]
        press = pressure_hpa(alt)
        return (M.MAVLink_highres_imu_message,
                (us, a[0], a[1], a[2], w[0], w[1], w[2], mag[0], mag[1], mag[2], press, 0.0,
                 alt, 25.0, 0x1FFF, 0))
    if mid == ALTITUDE:
        up = -s.pos_ned[2]
        amsl = srv.geo.origin.alt_m + up
        return (M.MAVLink_altitude_message, (us, amsl, amsl, up, up, NAN, up))
    if mid == ODOMETRY:
        q = s.q_ned_frd
        vb = wire.qrot(wire.qconj(q), s.vel_ned)
        w = s.rates_frd
        p = s.pos_ned
        return (M.MAVLink_odometry_message,
                (us, 1, 12, p[0], p[1], p[2], q, vb[0], vb[1], vb[2], w[0], w[1], w[2],
                 _NAN21, _NAN21, 0, 0, 100))
    if mid == AUTOPILOT_VERSION:
        return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0,
                                            [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                            0x5349544C00000000 + srv.sysid - 1)
    return build(srv, mid, link, us)


def build(srv, mid: int, link, us: int | None = None):
    """The message ``mid`` for ``link`` now: (class, field values), or None (nothing to send).
    ``us``: the clock's t_us, when the caller (:func:`message`) has read it already."""
    if us is None:
        us = srv.clock.t_us
    ms = us // 1000
    if mid == GPS_RAW_INT:
        s = srv.snapshot()
        lat, lon, alt = srv.geo.global_int_from_ned(s.pos_ned)
        v = s.vel_ned
        gs = math.hypot(v[0], v[1])
        cog = int(round(math.degrees(math.atan2(v[1], v[0])) * 100.0)) % 36000
        alt_mm = int(round(alt * 1000.0))
        return (M.MAVLink_gps_raw_int_message,
                (srv.unix_epoch_us + us, GPS_FIX_3D, lat, lon, alt_mm, GPS_EPH_CM, GPS_EPV_CM,
                 int(round(gs * 100.0)), cog, GPS_SATELLITES, alt_mm, GPS_H_ACC_MM, GPS_V_ACC_MM,
                 GPS_VEL_ACC_MM_S, 0, 0))
    if mid == GPS_GLOBAL_ORIGIN:
        if mid in link.sent_once:
            return None
        link.sent_once.add(mid)
        o = srv.geo.origin
        return (M.MAVLink_gps_global_origin_message,
                (int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)),
                 int(round(o.alt_m * 1000.0)), us))
    if mid == ESTIMATOR_STATUS:
        nz = srv.cfg.sitl.noise
        h_acc = math.hypot(nz.pos_std_m[0], nz.pos_std_m[1]) if nz.enabled else 0.0
        v_acc = nz.pos_std_m[2] if nz.enabled else 0.0
        return (M.MAVLink_estimator_status_message,
                (us, EKF_FLAGS, 0.0, 0.0, 0.0, NAN, NAN, NAN, h_acc, v_acc))
    if mid == SERVO_OUTPUT_RAW:
        # the collective thrust as each motor's PWM (the SITL's mixer is not PX4's: no
        # per-motor split); PWM_MAIN_DIS when disarmed, as PX4 SIH (900)
        if srv.ap.armed:
            thr = wire.norm_from_thrust_n(srv.vehicle.u[0], srv.cfg.plant)
            pwm = int(round(PWM_MIN + (PWM_MAX - PWM_MIN) * max(0.0, min(1.0, thr))))
            out = (pwm, pwm, pwm, pwm)
        else:
            out = (PWM_DISARMED,) * 4
        return (M.MAVLink_servo_output_raw_message,
                (us & 0xFFFFFFFF, 0) + out + (PWM_DISARMED,) * 12)
    if mid == SCALED_PRESSURE:
        s = srv.snapshot()
        alt = srv.geo.origin.alt_m - s.pos_ned[2]
        return (M.MAVLink_scaled_pressure_message, (ms, pressure_hpa(alt), 0.0, temperature_cdeg(alt), 0))
    if mid == VIBRATION:
        # the plant has no vibration and no clipping
        return (M.MAVLink_vibration_message, (us, 0.0, 0.0, 0.0, 0, 0, 0))
    if mid == MISSION_CURRENT:
        # the mission manager's values (plant_sitl/mission.py, navigator.py); with no mission
        # seq 0, total 65535, MISSION_STATE_NO_MISSION, as PX4 main says with none
        ap = srv.ap
        n = len(ap.mp.mission)
        mode = ap.nav_state
        return (M.MAVLink_mission_current_message,
                (ap.nav.seq if n else 0, n if n else 65535,
                 ap.nav.state(n, mode == wire.MISSION, mode == wire.HOLD), mission_mode(mode)))
    if mid == POSITION_TARGET_GLOBAL_INT:
        ap = srv.ap
        r = srv.vehicle.pos_ref
        if not ap.armed or ap.nav_state == wire.OFFBOARD or srv.vehicle.source != "position" \
                or r is None:
            return None
        p = wire.ned_from_enu(r.pos_enu_m)
        vv = wire.ned_from_enu(r.vel_enu_m_s)
        lat, lon, alt = srv.geo.global_int_from_ned(p)
        return (M.MAVLink_position_target_global_int_message,
                (ms, 5, 0, lat, lon, alt, vv[0], vv[1], vv[2], 0.0, 0.0, 0.0,
                 wire.yaw_ned_from_yaw_enu(r.yaw_rad), 0.0))
    if mid == CURRENT_MODE:
        mode = srv.ap.nav_state
        custom = wire.custom_mode_of(mode)
        return (D.MAVLink_current_mode_message, (STANDARD_MODE.get(mode, 0), custom, custom))
    raise KeyError(mid)
