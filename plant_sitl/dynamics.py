"""Quadrotor dynamics of the paper (eqs. 1-2, Table 1) with the ERRATA readings.

State x (paper frame, world ENU, ZYX Euler angles, 12 floats):
    (x, y, z, x_dot, y_dot, z_dot, phi, theta, psi, phi_dot, theta_dot, psi_dot)
Input u (held over a step): (u_T, u_phi, u_theta, u_psi, omega_bar) in N, N m, N m, N m and
rotor-speed units (omega_bar = Omega_4 + Omega_3 - Omega_2 - Omega_1, ERRATA 10).
Disturbance d (held over a step): (d_x, d_y, d_z, d_phi, d_theta, d_psi), accelerations.

    x_ddot     = -k_x/m x_dot + (c_phi c_psi s_theta + s_phi s_psi) u_T / m + d_x
    y_ddot     = -k_y/m y_dot + (c_phi s_psi s_theta - s_phi c_psi) u_T / m + d_y
    z_ddot     = -k_z/m z_dot + c_phi c_theta u_T / m - g + d_z
    phi_ddot   = (theta_dot psi_dot (J_theta - J_psi) - J_r theta_dot omega_bar
                  - k_phi phi_dot |phi_dot| + u_phi) / J_phi + d_phi             (ERRATA 5)
    theta_ddot = (phi_dot psi_dot (J_psi - J_phi) - J_r phi_dot omega_bar
                  - k_theta theta_dot |theta_dot| + u_theta) / J_theta + d_theta
    psi_ddot   = (phi_dot theta_dot (J_phi - J_theta) - k_psi psi_dot |psi_dot|
                  + u_psi) / J_psi + d_psi                                        (ERRATA 6)

Everything here is a pure function of (state, input, disturbance, parameters).
:func:`rk4_step` is the hand-inlined fixed-step RK4 the loops use; :func:`deriv` is the
readable right-hand side it is tested against.
"""

from __future__ import annotations

import math
from typing import NamedTuple

State = tuple  # 12 floats, see the module docstring


class PlantParams(NamedTuple):
    mass_kg: float
    gravity_m_s2: float
    drag_lin_over_m: tuple[float, float, float]     # k_x/m, k_y/m, k_z/m
    inertia_kg_m2: tuple[float, float, float]
    rotor_inertia_kg_m2: float
    drag_ang: tuple[float, float, float]
    thrust_coeff: float
    torque_coeff: float
    arm_length_m: float
    rotor_thrust_min_n: float                        # -inf = unlimited
    rotor_thrust_max_n: float                        # inf = unlimited


def plant_params(cfg) -> PlantParams:
    """The true parameters from a :class:`offboard.config.PlantConfig` (scales applied)."""
    m = cfg.mass_kg * cfg.mass_scale
    ds = cfg.drag_scale
    return PlantParams(
        mass_kg=m,
        gravity_m_s2=cfg.gravity_m_s2,
        drag_lin_over_m=tuple(k * ds / m for k in cfg.drag_lin_n_s_m),
        inertia_kg_m2=tuple(j * cfg.inertia_scale for j in cfg.inertia_kg_m2),
        rotor_inertia_kg_m2=cfg.rotor_inertia_kg_m2,
        drag_ang=tuple(k * ds for k in cfg.drag_ang_n_s_rad),
        thrust_coeff=cfg.thrust_coeff,
        torque_coeff=cfg.torque_coeff,
        arm_length_m=cfg.arm_length_m,
        rotor_thrust_min_n=-math.inf if cfg.rotor_thrust_min_n is None else cfg.rotor_thrust_min_n,
        rotor_thrust_max_n=math.inf if cfg.rotor_thrust_max_n is None else cfg.rotor_thrust_max_n,
    )


def mix(P: PlantParams, thrust_n: float, tau0: float, tau1: float, tau2: float):
    """Eq. 2 inverted: rotor commands for (u_T, u_phi, u_theta, u_psi), clipped per rotor.

    Returns (u, saturated) with u = (u_T, u_phi, u_theta, u_psi, omega_bar) as realised by
    the clipped rotors. Rotor i's thrust is k_T Omega_i, limited to [min, max] N.
    """
    kt = P.thrust_coeff
    a = thrust_n / kt
    b = tau0 / (kt * P.arm_length_m)
    c = tau1 / (kt * P.arm_length_m)
    d = tau2 / P.torque_coeff
    w13 = 0.5 * (a + d)
    w24 = 0.5 * (a - d)
    w1 = 0.5 * (w13 + c)
    w3 = 0.5 * (w13 - c)
    w2 = 0.5 * (w24 + b)
    w4 = 0.5 * (w24 - b)
    lo = P.rotor_thrust_min_n / kt
    hi = P.rotor_thrust_max_n / kt
    sat = False
    if w1 < lo: w1, sat = lo, True
    elif w1 > hi: w1, sat = hi, True
    if w2 < lo: w2, sat = lo, True
    elif w2 > hi: w2, sat = hi, True
    if w3 < lo: w3, sat = lo, True
    elif w3 > hi: w3, sat = hi, True
    if w4 < lo: w4, sat = lo, True
    elif w4 > hi: w4, sat = hi, True
    if sat:
        l_kt = kt * P.arm_length_m
        u = (kt * (w1 + w2 + w3 + w4), l_kt * (w2 - w4), l_kt * (w1 - w3),
             P.torque_coeff * (w1 - w2 + w3 - w4), w4 + w3 - w2 - w1)
    else:
        u = (thrust_n, tau0, tau1, tau2, w4 + w3 - w2 - w1)
    return u, sat


def deriv(x: State, u, d, P: PlantParams) -> tuple:
    """dx/dt of eqs. 1a-1b (readable reference implementation)."""
    _, _, _, vx, vy, vz, ph, th, ps, p, q, r = x
    ut, uph, uth, ups, ob = u
    m, g = P.mass_kg, P.gravity_m_s2
    kx, ky, kz = P.drag_lin_over_m
    jx, jy, jz = P.inertia_kg_m2
    jr = P.rotor_inertia_kg_m2
    kp, kq, kr = P.drag_ang
    cph, sph = math.cos(ph), math.sin(ph)
    cth, sth = math.cos(th), math.sin(th)
    cps, sps = math.cos(ps), math.sin(ps)
    ax = -kx * vx + (cph * cps * sth + sph * sps) * ut / m + d[0]
    ay = -ky * vy + (cph * sps * sth - sph * cps) * ut / m + d[1]
    az = -kz * vz + cph * cth * ut / m - g + d[2]
    pd = (q * r * (jy - jz) - jr * q * ob - kp * p * abs(p) + uph) / jx + d[3]
    qd = (p * r * (jz - jx) - jr * p * ob - kq * q * abs(q) + uth) / jy + d[4]
    rd = (p * q * (jx - jy) - kr * r * abs(r) + ups) / jz + d[5]
    return (vx, vy, vz, ax, ay, az, p, q, r, pd, qd, rd)


def rk4_generic(x: State, u, d, dt: float, P: PlantParams) -> tuple:
    """Classic RK4 on :func:`deriv` (slow; the oracle for :func:`rk4_step`)."""
    k1 = deriv(x, u, d, P)
    k2 = deriv(tuple(a + 0.5 * dt * b for a, b in zip(x, k1)), u, d, P)
    k3 = deriv(tuple(a + 0.5 * dt * b for a, b in zip(x, k2)), u, d, P)
    k4 = deriv(tuple(a + dt * b for a, b in zip(x, k3)), u, d, P)
    return tuple(a + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4))


class Rk4Plant:
    """Fast fixed-step RK4 for one parameter set: the constants are bound once."""

    __slots__ = ("params", "dt", "_c", "step")

    def __init__(self, P: PlantParams, dt: float):
        self.params = P
        self.dt = dt
        jx, jy, jz = P.inertia_kg_m2
        self._c = (1.0 / P.mass_kg, P.gravity_m_s2) + tuple(P.drag_lin_over_m) + (
            1.0 / jx, 1.0 / jy, 1.0 / jz, jy - jz, jz - jx, jx - jy, P.rotor_inertia_kg_m2) \
            + tuple(P.drag_ang)
        self.step = _make_rk4(self._c, dt)


def _make_rk4(c, h):
    """Build the hand-inlined RK4 step with the constants bound as closure cells."""
    (im, g, kx, ky, kz, ijx, ijy, ijz, a1, a2, a3, jr, kp, kq, kr) = c
    h2 = 0.5 * h
    h6 = h / 6.0
    cos, sin = math.cos, math.sin

    def step(x: State, u, d) -> tuple:
        """x(t + dt) for input u and disturbance d held over the step."""
        px, py, pz, vx, vy, vz, ph, th, ps, p, q, r = x
        ut, uph, uth, ups, ob = u
        dx, dy, dz, dph, dth, dps = d
        ct = ut * im
        # terms that do not change within the step: torque/J + disturbance, gyroscopic J_r ob
        bp = uph * ijx + dph
        bq = uth * ijy + dth
        br = ups * ijz + dps
        jro = jr * ob
        # ---- stage 1
        p1, q1, r1 = p, q, r
        pd1 = (q1 * (r1 * a1 - jro) - kp * p1 * abs(p1)) * ijx + bp
        qd1 = (p1 * (r1 * a2 - jro) - kq * q1 * abs(q1)) * ijy + bq
        rd1 = (p1 * q1 * a3 - kr * r1 * abs(r1)) * ijz + br
        cph, sph, cth, sth, cps, sps = cos(ph), sin(ph), cos(th), sin(th), cos(ps), sin(ps)
        ax1 = -kx * vx + (cph * cps * sth + sph * sps) * ct + dx
        ay1 = -ky * vy + (cph * sps * sth - sph * cps) * ct + dy
        az1 = -kz * vz + cph * cth * ct - g + dz
        # ---- stage 2
        p2, q2, r2 = p + h2 * pd1, q + h2 * qd1, r + h2 * rd1
        ph2, th2, ps2 = ph + h2 * p1, th + h2 * q1, ps + h2 * r1
        vx2, vy2, vz2 = vx + h2 * ax1, vy + h2 * ay1, vz + h2 * az1
        pd2 = (q2 * (r2 * a1 - jro) - kp * p2 * abs(p2)) * ijx + bp
        qd2 = (p2 * (r2 * a2 - jro) - kq * q2 * abs(q2)) * ijy + bq
        rd2 = (p2 * q2 * a3 - kr * r2 * abs(r2)) * ijz + br
        cph, sph, cth, sth, cps, sps = cos(ph2), sin(ph2), cos(th2), sin(th2), cos(ps2), sin(ps2)
        ax2 = -kx * vx2 + (cph * cps * sth + sph * sps) * ct + dx
        ay2 = -ky * vy2 + (cph * sps * sth - sph * cps) * ct + dy
        az2 = -kz * vz2 + cph * cth * ct - g + dz
        # ---- stage 3
        p3, q3, r3 = p + h2 * pd2, q + h2 * qd2, r + h2 * rd2
        ph3, th3, ps3 = ph + h2 * p2, th + h2 * q2, ps + h2 * r2
        vx3, vy3, vz3 = vx + h2 * ax2, vy + h2 * ay2, vz + h2 * az2
        pd3 = (q3 * (r3 * a1 - jro) - kp * p3 * abs(p3)) * ijx + bp
        qd3 = (p3 * (r3 * a2 - jro) - kq * q3 * abs(q3)) * ijy + bq
        rd3 = (p3 * q3 * a3 - kr * r3 * abs(r3)) * ijz + br
        cph, sph, cth, sth, cps, sps = cos(ph3), sin(ph3), cos(th3), sin(th3), cos(ps3), sin(ps3)
        ax3 = -kx * vx3 + (cph * cps * sth + sph * sps) * ct + dx
        ay3 = -ky * vy3 + (cph * sps * sth - sph * cps) * ct + dy
        az3 = -kz * vz3 + cph * cth * ct - g + dz
        # ---- stage 4
        p4, q4, r4 = p + h * pd3, q + h * qd3, r + h * rd3
        ph4, th4, ps4 = ph + h * p3, th + h * q3, ps + h * r3
        vx4, vy4, vz4 = vx + h * ax3, vy + h * ay3, vz + h * az3
        pd4 = (q4 * (r4 * a1 - jro) - kp * p4 * abs(p4)) * ijx + bp
        qd4 = (p4 * (r4 * a2 - jro) - kq * q4 * abs(q4)) * ijy + bq
        rd4 = (p4 * q4 * a3 - kr * r4 * abs(r4)) * ijz + br
        cph, sph, cth, sth, cps, sps = cos(ph4), sin(ph4), cos(th4), sin(th4), cos(ps4), sin(ps4)
        ax4 = -kx * vx4 + (cph * cps * sth + sph * sps) * ct + dx
        ay4 = -ky * vy4 + (cph * sps * sth - sph * cps) * ct + dy
        az4 = -kz * vz4 + cph * cth * ct - g + dz
        return (
            px + h6 * (vx + 2.0 * (vx2 + vx3) + vx4),
            py + h6 * (vy + 2.0 * (vy2 + vy3) + vy4),
            pz + h6 * (vz + 2.0 * (vz2 + vz3) + vz4),
            vx + h6 * (ax1 + 2.0 * (ax2 + ax3) + ax4),
            vy + h6 * (ay1 + 2.0 * (ay2 + ay3) + ay4),
            vz + h6 * (az1 + 2.0 * (az2 + az3) + az4),
            ph + h6 * (p1 + 2.0 * (p2 + p3) + p4),
            th + h6 * (q1 + 2.0 * (q2 + q3) + q4),
            ps + h6 * (r1 + 2.0 * (r2 + r3) + r4),
            p + h6 * (pd1 + 2.0 * (pd2 + pd3) + pd4),
            q + h6 * (qd1 + 2.0 * (qd2 + qd3) + qd4),
            r + h6 * (rd1 + 2.0 * (rd2 + rd3) + rd4),
        )
    return step


def hover_input(P: PlantParams) -> tuple:
    """The input that holds a level vehicle still (u_T = m g, no torque)."""
    return (P.mass_kg * P.gravity_m_s2, 0.0, 0.0, 0.0, 0.0)


def tilt_rad(phi: float, theta: float) -> float:
    """Angle between body up and world up: acos(cos(phi) cos(theta))."""
    c = math.cos(phi) * math.cos(theta)
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


def ground_contact(x: State, ground_z_m: float = 0.0) -> tuple[tuple, bool]:
    """Keep the vehicle on or above the ground plane; returns (state, on_ground).

    On contact the vehicle sits level-ish: downward velocity is removed, horizontal motion and
    rotation rates are stopped (friction), roll and pitch are levelled. Yaw is kept.
    """
    if x[2] > ground_z_m or (x[2] == ground_z_m and x[5] > 0.0):
        return x, False
    vz = x[5] if x[5] > 0.0 else 0.0
    return (x[0], x[1], ground_z_m, 0.0, 0.0, vz, 0.0, 0.0, x[8], 0.0, 0.0, 0.0), True
