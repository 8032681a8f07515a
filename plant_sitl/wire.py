"""The SITL's own reading of the wire: frames, thrust and PX4 modes.

Written independently of the daemon's ``offboard.frames`` / ``offboard.px4_modes`` (the import
rule forbids using them), so that a conversion bug cannot cancel itself out on both ends of
the wire. Tested against the README's golden pairs.

Plant (paper) frame: world ENU (x east, y north, z up), body FLU, ZYX Euler angles
(phi, theta, psi), psi = 0 nose east. Wire frame: local NED, body FRD; quaternions are
scalar-first [w, x, y, z] and ``q_ned_frd`` rotates FRD vectors into NED.

This module composes quaternions (the daemon's side uses rotation matrices):

    q_ned_frd = Q_NED_ENU * q_enu_flu(phi, theta, psi) * Q_FLU_FRD

with Q_NED_ENU the half-turn about (1, 1, 0)/sqrt 2 (swaps x and y, flips z) and Q_FLU_FRD
the half-turn about x. Both are their own inverses up to sign.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_H = math.sqrt(0.5)
Q_NED_ENU: Quat = (0.0, _H, _H, 0.0)
Q_FLU_FRD: Quat = (0.0, 1.0, 0.0, 0.0)


# ------------------------------------------------------------------------------ vectors

def ned_from_enu(v: Vec3) -> Vec3:
    """A world vector, ENU -> NED."""
    return (v[1], v[0], -v[2])


enu_from_ned = ned_from_enu             # a world vector, NED -> ENU: the same swap and flip


def frd_from_flu(v: Vec3) -> Vec3:
    """A body vector, FLU -> FRD (and back: flu_from_frd, the same flip)."""
    return (v[0], -v[1], -v[2])


flu_from_frd = frd_from_flu


# ------------------------------------------------------------------------------ quaternions

def qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def qnorm(q) -> float:
    return math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def qcanon(q: Quat) -> Quat:
    """Unit quaternion with w >= 0 (q and -q are the same rotation)."""
    n = qnorm(q)
    s = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


def qrot(q: Quat, v: Vec3) -> Vec3:
    """Rotate v by the unit quaternion q (q v q*)."""
    r = qmul(qmul(q, (0.0, v[0], v[1], v[2])), qconj(q))
    return (r[1], r[2], r[3])


def q_enu_flu_from_euler(phi: float, theta: float, psi: float) -> Quat:
    """ZYX: q = qz(psi) qy(theta) qx(phi)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr)


def euler_from_q_enu_flu(q: Quat) -> Vec3:
    """ZYX Euler angles (phi, theta in [-pi/2, pi/2], psi) of a unit quaternion."""
    w, x, y, z = q
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    theta = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (phi, theta, psi)


def q_ned_frd_from_euler_enu(phi: float, theta: float, psi: float) -> Quat:
    """The wire attitude of the plant's Euler angles."""
    return qcanon(qmul(qmul(Q_NED_ENU, q_enu_flu_from_euler(phi, theta, psi)), Q_FLU_FRD))


def euler_enu_from_q_ned_frd(q: Quat) -> Vec3:
    """The plant's Euler angles of a wire attitude (q need not be normalised, not zero)."""
    q_enu_flu = qmul(qmul(Q_NED_ENU, qcanon(q)), Q_FLU_FRD)   # both half-turns self-inverse
    return euler_from_q_enu_flu(qcanon(q_enu_flu))


def ned_euler_from_q_ned_frd(q: Quat) -> Vec3:
    """(roll, pitch, yaw) as MAVLink ATTITUDE reports them (ZYX of q_ned_frd)."""
    return euler_from_q_enu_flu(qcanon(q))


def yaw_ned_from_yaw_enu(psi: float) -> float:
    """Heading from north, clockwise, of a paper yaw (from east, counter-clockwise)."""
    return wrap_pi(0.5 * math.pi - psi)


def yaw_enu_from_yaw_ned(yaw: float) -> float:
    return wrap_pi(0.5 * math.pi - yaw)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ------------------------------------------------------------------------------ rates

def body_rates_flu_from_euler_rates(euler: Vec3, euler_rates: Vec3) -> Vec3:
    """(p, q, r) body rates of ZYX Euler-angle rates."""
    phi, theta, _ = euler
    dphi, dtheta, dpsi = euler_rates
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (dphi - sth * dpsi, cphi * dtheta + sphi * cth * dpsi, -sphi * dtheta + cphi * cth * dpsi)


def euler_rates_from_body_rates_flu(euler: Vec3, w: Vec3) -> Vec3:
    phi, theta, _ = euler
    p, q, r = w
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth = math.cos(theta)
    if abs(cth) < 1e-6:
        cth = 1e-6 if cth >= 0.0 else -1e-6
    tth = math.sin(theta) / cth
    return (p + (sphi * q + cphi * r) * tth, cphi * q - sphi * r, (sphi * q + cphi * r) / cth)


# ------------------------------------------------------------------------------ thrust

def full_scale_thrust_n(airframe) -> float:
    """Total thrust at normalised thrust 1 for the airframe's configured thrust model.

    ``hover``: 1.0 -> weight / hover_thrust_norm; ``rotor_max``: 1.0 -> 4 x rotor_thrust_max_n.
    The weight is the configured (nominal) mass times g: the map belongs to the motors.
    """
    tm = airframe.thrust_model
    if tm.kind == "rotor_max":
        return 4.0 * airframe.rotor_thrust_max_n
    if tm.kind == "hover":
        return airframe.mass_kg * airframe.gravity_m_s2 / tm.hover_thrust_norm
    raise ValueError(f"unknown thrust model {tm.kind!r}")


def thrust_n_from_norm(thrust_norm: float, airframe) -> float:
    return thrust_norm * full_scale_thrust_n(airframe)


def norm_from_thrust_n(thrust_n: float, airframe) -> float:
    return thrust_n / full_scale_thrust_n(airframe)


# ------------------------------------------------------------------------------ PX4 modes
# HEARTBEAT.custom_mode = main << 16 | sub << 24 (px4_custom_mode.h, little-endian u32).

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = \
    1, 2, 3, 4, 5, 6, 7
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6
SUB_POSCTL_ORBIT = 1

# nav states the SITL implements, by (main, sub)
MODE_NAMES = {
    (MAIN_MANUAL, 0): "MANUAL", (MAIN_ALTCTL, 0): "ALTCTL", (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_ACRO, 0): "ACRO", (MAIN_OFFBOARD, 0): "OFFBOARD", (MAIN_STABILIZED, 0): "STABILIZED",
    (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF", (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_MISSION): "AUTO.MISSION", (MAIN_AUTO, SUB_RTL): "AUTO.RTL",
    (MAIN_AUTO, SUB_LAND): "AUTO.LAND", (MAIN_POSCTL, SUB_POSCTL_ORBIT): "POSCTL.ORBIT",
}
MANUAL_MODES = frozenset({(MAIN_MANUAL, 0), (MAIN_ALTCTL, 0), (MAIN_POSCTL, 0), (MAIN_ACRO, 0),
                          (MAIN_STABILIZED, 0)})
OFFBOARD = (MAIN_OFFBOARD, 0)
HOLD = (MAIN_AUTO, SUB_LOITER)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LAND = (MAIN_AUTO, SUB_LAND)
RTL = (MAIN_AUTO, SUB_RTL)
MISSION = (MAIN_AUTO, SUB_MISSION)
POSCTL = (MAIN_POSCTL, 0)
ALTCTL = (MAIN_ALTCTL, 0)
ORBIT = (MAIN_POSCTL, SUB_POSCTL_ORBIT)

# MAV_SEVERITY (STATUSTEXT)
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

# HEARTBEAT.base_mode flags
FLAG_CUSTOM = 1
FLAG_AUTO = 4
FLAG_GUIDED = 8
FLAG_STABILIZE = 16
FLAG_MANUAL = 64
FLAG_ARMED = 128


def custom_mode_of(mode: tuple[int, int]) -> int:
    main, sub = mode
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def mode_of_custom(custom_mode: int) -> tuple[int, int]:
    return ((int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF)


def mode_name(mode: tuple[int, int]) -> str:
    return MODE_NAMES.get(mode, f"UNKNOWN({mode[0]}.{mode[1]})")


def base_mode_of(mode: tuple[int, int], armed: bool, offboard_control: bool = True) -> int:
    """PX4's base_mode for a nav state (streams/HEARTBEAT.hpp + commander's mode flags).

    In OFFBOARD, STABILIZE_ENABLED follows PX4's control-mode flags, which come from the last
    offboard setpoint ever received: genuine PX4 main reports 1 in OFFBOARD before any
    setpoint, 17 (145 armed) once one has arrived (``offboard_control``)."""
    b = FLAG_CUSTOM
    if armed:
        b |= FLAG_ARMED
    main = mode[0]
    if main == MAIN_AUTO:
        b |= FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
    elif main == MAIN_OFFBOARD:
        if offboard_control:
            b |= FLAG_STABILIZE
    elif main in (MAIN_ALTCTL, MAIN_POSCTL, MAIN_STABILIZED):
        b |= FLAG_MANUAL | FLAG_STABILIZE
    elif main in (MAIN_MANUAL, MAIN_ACRO):
        b |= FLAG_MANUAL
    return b


def mode_from_set_mode(main: float, sub: float) -> tuple[int, int] | None:
    """(main, sub) of DO_SET_MODE param2/param3 if the SITL implements it, else None.
    AUTO with sub 0 means MISSION (as in PX4's commander)."""
    if not (math.isfinite(main) and math.isfinite(sub)):
        return None
    m, s = int(round(main)), int(round(sub))
    if m == MAIN_AUTO and s == 0:
        s = SUB_MISSION
    mode = (m, s)
    return mode if mode in MODE_NAMES else None
