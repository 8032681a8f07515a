"""The one module of the daemon that converts between the controller's frame and the wire's.

Controller (paper) frame: world ENU (x east, y north, z up), body FLU (x forward, y left,
z up), ZYX Euler angles (phi roll, theta pitch, psi yaw), psi = 0 is nose east.
Wire (MAVLink / PX4) frame: local NED (x north, y east, z down), body FRD.

    v_ned = (v_enu.y, v_enu.x, -v_enu.z)        v_frd = (v_flu.x, -v_flu.y, -v_flu.z)
    R_ned_frd = T R_enu_flu F,  T = [[0,1,0],[1,0,0],[0,0,-1]],  F = diag(1,-1,-1)

so the paper's psi = 0 (nose east) is NED yaw pi/2, paper pitch theta > 0 (nose down, towards
+x) is NED pitch -theta, and roll is the same. Quaternions are scalar-first [w, x, y, z] and
``q_ned_frd`` rotates FRD vectors into NED (MAVLink's convention). The golden pairs in the
README are tested against this module and, independently, against the SITL's own reading.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def ned_to_enu(v: Vec3) -> Vec3:
    return (v[1], v[0], -v[2])


def flu_to_frd(v: Vec3) -> Vec3:
    return (v[0], -v[1], -v[2])


# both swaps are their own inverses: one function each way
enu_to_ned = ned_to_enu
frd_to_flu = flu_to_frd


def _rot_zyx(roll: float, pitch: float, yaw: float) -> list[list[float]]:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]]


def _quat_from_matrix(m) -> Quat:
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s)
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2.0
        q = ((m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s)
    elif m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2.0
        q = ((m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s)
    else:
        s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2.0
        q = ((m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s)
    if q[0] < 0.0:            # canonical sign: w >= 0
        q = (-q[0], -q[1], -q[2], -q[3])
    n = math.sqrt(sum(c * c for c in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _matrix_from_quat(q: Quat) -> list[list[float]]:
    w, x, y, z = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def _t_r_f(m):
    # T m F with T = [[0,1,0],[1,0,0],[0,0,-1]], F = diag(1,-1,-1): rows swapped/negated,
    # columns 1 and 2 negated
    rows = [m[1], m[0], [-v for v in m[2]]]
    return [[r[0], -r[1], -r[2]] for r in rows]


def q_ned_frd_from_paper_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """Attitude setpoint on the wire for the paper's (phi, theta, psi)."""
    return _quat_from_matrix(_t_r_f(_rot_zyx(roll, pitch, yaw)))


def paper_euler_from_q_ned_frd(q: Quat) -> Vec3:
    """The paper's (phi, theta, psi) of a wire attitude (ZYX, pitch in [-pi/2, pi/2])."""
    m = _t_r_f(_matrix_from_quat(q))     # T and F are their own inverses
    pitch = -math.asin(max(-1.0, min(1.0, m[2][0])))
    roll = math.atan2(m[2][1], m[2][2])
    yaw = math.atan2(m[1][0], m[0][0])
    return (roll, pitch, yaw)


def paper_yaw_from_ned_yaw(yaw_ned: float) -> float:
    """psi (paper, from east, counter-clockwise) of a NED heading (from north, clockwise)."""
    return math.atan2(math.cos(yaw_ned), math.sin(yaw_ned))


ned_yaw_from_paper_yaw = paper_yaw_from_ned_yaw     # the reflection about NE is its own inverse


def body_rates_flu_from_euler_rates(euler: Vec3, euler_rates: Vec3) -> Vec3:
    """(p, q, r) body FLU rates of ZYX Euler rates."""
    r, p, _ = euler
    dr, dp, dy = euler_rates
    sr, cr = math.sin(r), math.cos(r)
    sp, cp = math.sin(p), math.cos(p)
    return (dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy)


def euler_rates_from_body_rates_flu(euler: Vec3, rates_flu: Vec3) -> Vec3:
    """ZYX Euler rates of body FLU rates (singular at pitch = +-pi/2)."""
    r, p, _ = euler
    wx, wy, wz = rates_flu
    sr, cr = math.sin(r), math.cos(r)
    cp = math.cos(p)
    tp = math.tan(p)
    return (wx + sr * tp * wy + cr * tp * wz, cr * wy - sr * wz, (sr * wy + cr * wz) / cp)


# Golden pairs (paper Euler angles [rad] -> q_ned_frd [w, x, y, z]); the README prints them
# and both this module and the SITL's own conversion are tested against them.
GOLDEN_PAIRS = (
    ((0.0, 0.0, 0.0), (0.707106781187, 0.0, 0.0, 0.707106781187)),      # level, nose east
    ((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0, 0.0)),                     # level, nose north
    ((0.1, 0.0, 0.0), (0.706223081837, 0.035340609509, 0.035340609509, 0.706223081837)),
    ((0.0, 0.1, 0.0), (0.706223081837, 0.035340609509, -0.035340609509, 0.706223081837)),
    ((0.1, -0.2, 0.3), (0.802775128945, -0.019152836854, 0.109763405740, 0.585779187022)),
    ((0.3, 0.2, -2.5), (0.454159752822, -0.021625119986, -0.177160019173, -0.872860584921)),
)
