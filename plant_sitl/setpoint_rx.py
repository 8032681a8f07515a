"""The SITL's setpoint intake: SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and
SET_POSITION_TARGET_GLOBAL_INT as PX4's mavlink_receiver takes them.

Each function takes the :class:`plant_sitl.server.SitlServer` (``srv``) first: it checks the
target, the type mask and every value it uses (a refused message is counted by reason, never
flown), converts the wire's NED/FRD to the plant's ENU/FLU (plant_sitl/wire.py, the SITL's
own conversions) and hands the autopilot a :class:`Setpoint`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.control import AttitudeThrustCmd

from . import wire

NAN = float("nan")


class SetpointKind:
    ATTITUDE = "attitude"
    RATES = "rates"
    POSITION = "position"


@dataclass
class Setpoint:
    kind: str
    att: AttitudeThrustCmd | None = None          # attitude (paper frame, thrust N)
    rates_flu: tuple | None = None                # rates mode: body FLU rad/s (NaN = hold)
    thrust_n: float = 0.0
    pos_enu_m: tuple | None = None                # position mode (None entries not used)
    vel_enu_m_s: tuple | None = None
    yaw_enu_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    acc_enu_m_s2: tuple | None = None             # acceleration feed-forward (None: not used)


def attitude_target(srv, link, m) -> None:
    if not srv._for_me(m):
        return
    mask = m.type_mask
    if mask & 32:                               # THRUST_BODY_SET
        tb = getattr(m, "thrust_body", None)
        if tb is None:
            return srv._refuse("thrust_body_missing")
        thrust = -float(tb[2])
    elif mask & 64:                             # THROTTLE_IGNORE: no signal (PX4 #27627)
        return srv._refuse("throttle_ignore")
    else:
        thrust = float(m.thrust)
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        return srv._refuse("thrust")
    thrust_n = wire.thrust_n_from_norm(thrust, srv.cfg.plant)
    if not mask & 128:
        q = tuple(float(c) for c in m.q)
        if not all(map(math.isfinite, q)):
            return srv._refuse("q_nonfinite")
        n = wire.qnorm(q)
        if abs(n - 1.0) > 1e-3:
            return srv._refuse("q_norm")
        bq = srv.telemetry.att_bias_q(srv.clock.k)
        if bq is not None:
            # PX4 holds its (biased) estimate q_true b on the target: the truth goes to q b^-1
            q = wire.qmul(q, wire.qconj(bq))
        phi, theta, psi = wire.euler_enu_from_q_ned_frd(q)
        yaw_rate = 0.0
        if not mask & 4:
            if not math.isfinite(m.body_yaw_rate):
                return srv._refuse("yaw_rate")
            yaw_rate = -float(m.body_yaw_rate)  # FRD z down -> paper yaw rate (up)
        sp = Setpoint(SetpointKind.ATTITUDE, att=AttitudeThrustCmd(phi, theta, psi, thrust_n, yaw_rate),
                      thrust_n=thrust_n)
    else:
        if mask & 3:
            return srv._refuse("rates_incomplete")
        rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate if not mask & 4 else NAN)
        if not (math.isfinite(rates[0]) and math.isfinite(rates[1])) or \
                (not mask & 4 and not math.isfinite(rates[2])):
            return srv._refuse("rates_nonfinite")
        sp = Setpoint(SetpointKind.RATES, rates_flu=wire.flu_from_frd(rates), thrust_n=thrust_n)
    _accept(srv, m, sp)


def position_target(srv, link, m, global_int: bool = False) -> None:
    """SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED 1, BODY_NED 8) and
    SET_POSITION_TARGET_GLOBAL_INT (GLOBAL_INT 5: alt AMSL, GLOBAL_RELATIVE_ALT_INT 6:
    above home, GLOBAL_TERRAIN_ALT_INT 11: above the SITL's flat ground at the origin) as
    PX4's mavlink_receiver takes them: fields ignored by type_mask, position, velocity and
    acceleration in any combination (acceleration alone too), FORCE_SET refused; the
    global position goes through plant_sitl/geo.py."""
    if not srv._for_me(m):
        return
    mask = m.type_mask
    frame = m.coordinate_frame
    if frame not in ((5, 6, 11) if global_int else (1, 8)):
        srv._refuse("frame")
        name = "GLOBAL_INT" if global_int else "LOCAL_NED"
        srv.ap._event(srv.t_s, 2, f"SET_POSITION_TARGET_{name}: frame {frame} unsupported")
        return
    if mask & 512:
        return srv._refuse("force")
    pos_used = [not mask & b for b in (1, 2, 4)]
    vel_used = [not mask & b for b in (8, 16, 32)]
    acc_used = [not mask & b for b in (64, 128, 256)]
    if frame == 8:
        pos_used = [False] * 3
    if not any(pos_used) and not any(vel_used) and not any(acc_used):
        return srv._refuse("nothing_used")
    if global_int:
        if pos_used[0] != pos_used[1]:
            return srv._refuse("lat_lon_incomplete")
        if pos_used[0] and not (abs(m.lat_int) <= 900_000_000 and abs(m.lon_int) <= 1_800_000_000):
            return srv._refuse("lat_lon_range")
        proj = srv.ap.proj
        alt = float(m.alt) + (srv.ap.home_global()[2] if frame == 6 else
                              proj.origin.alt_m if frame == 11 else 0.0)
        n, e = proj.project(m.lat_int * 1e-7, m.lon_int * 1e-7) if pos_used[0] else (NAN, NAN)
        raw_pos = (n, e, proj.origin.alt_m - alt)
    else:
        raw_pos = (m.x, m.y, m.z)
    pos = [float(v) if u else NAN for v, u in zip(raw_pos, pos_used)]
    vel = [float(v) if u else NAN for v, u in zip((m.vx, m.vy, m.vz), vel_used)]
    acc = [float(v) if u else NAN for v, u in zip((m.afx, m.afy, m.afz), acc_used)]
    if any(u and not math.isfinite(v) for v, u in zip(pos + vel + acc, pos_used + vel_used + acc_used)):
        return srv._refuse("position_nonfinite")
    if frame == 8:                               # body NED: rotate by the heading
        yaw = wire.yaw_ned_from_yaw_enu(srv.vehicle.x[8])
        c, s = math.cos(yaw), math.sin(yaw)

        def rotate(v, used):                    # the horizontal axes, unused ones 0
            vx = v[0] if used[0] else 0.0
            vy = v[1] if used[1] else 0.0
            return [c * vx - s * vy, s * vx + c * vy, v[2]]
        vel = rotate(vel, vel_used)
        if any(acc_used):
            acc = rotate(acc, acc_used)
    yaw = yaw_rate = None
    if not mask & 1024:
        if not math.isfinite(m.yaw):
            return srv._refuse("yaw")
        yaw = wire.yaw_enu_from_yaw_ned(float(m.yaw))
    if not mask & 2048:
        if not math.isfinite(m.yaw_rate):
            return srv._refuse("yaw_rate")
        yaw_rate = -float(m.yaw_rate)
    sp = Setpoint(SetpointKind.POSITION,
                  pos_enu_m=wire.enu_from_ned(tuple(pos)) if any(pos_used) else None,
                  vel_enu_m_s=wire.enu_from_ned(tuple(vel)) if any(vel_used) else None,
                  yaw_enu_rad=yaw, yaw_rate_rad_s=yaw_rate,
                  acc_enu_m_s2=wire.enu_from_ned(tuple(acc)) if any(acc_used) else None)
    _accept(srv, m, sp)


def position_target_global_int(srv, link, m) -> None:
    position_target(srv, link, m, global_int=True)


def _accept(srv, m, sp: Setpoint) -> None:
    """A valid setpoint message ``m``: to the autopilot, its stamp to the lockstep check
    (every setpoint message the SITL accepts goes through here)."""
    srv.stamps.observe((m.get_srcSystem(), m.get_srcComponent()), m.time_boot_ms,
                       srv.clock.time_boot_ms, 1000.0 * srv.ap.p["COM_OF_LOSS_T"])
    srv.ap.setpoint(srv.t_s, sp, m.time_boot_ms)
