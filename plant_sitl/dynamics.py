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
:func:`plant_deriv`, :func:`rk4_step` and :func:`mix_rotors` are laws (offboard.control.compile):
every simulator, compiled or not, calls these same functions.
"""

from __future__ import annotations

import math
from functools import partial
from math import cos, sin
from typing import NamedTuple

from offboard.control.compile import law
from offboard.control.inline import cpython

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


# MixerGeometry: rotor geometry and motor facts as data for :func:`mix_rotors` (another airframe
# is the same function with other numbers), flat so that the mixer unpacks it in one step:
# k_T, k_T l, k_tau; the rotor limits lo, hi in Omega units (rotor i's thrust is k_T Omega_i);
# rotor i's row of the inverse allocation t_i, r_i, p_i, y_i (its Omega per unit of the
# normalised demand u_T / k_T, u_phi / (k_T l), u_theta / (k_T l), u_psi / k_tau), rotor by
# rotor; o_i, rotor i's sign in omega_bar (ERRATA 10); ``forward``, rotor i's (roll, pitch,
# yaw) coefficients back to torque, per rotor (thrust is the plain sum)
MixerGeometry = NamedTuple("MixerGeometry", [
    ("kt", float), ("kt_l", float), ("ktau", float), ("lo", float), ("hi", float),
    *((f"{c}{i}", float) for i in (1, 2, 3, 4) for c in "trpy"),
    *((f"o{i}", float) for i in (1, 2, 3, 4)), ("forward", tuple)])


# the paper's plus configuration (eq. 2): rotor 1 front (+pitch), 2 left (+roll), 3 back, 4 right
PLUS_INVERSE = ((0.25, 0.0, 0.5, 0.25), (0.25, 0.5, 0.0, -0.25), (0.25, 0.0, -0.5, 0.25),
                (0.25, -0.5, 0.0, -0.25))
PLUS_FORWARD = ((0.0, 1.0, 1.0), (1.0, 0.0, -1.0), (0.0, -1.0, 1.0), (-1.0, 0.0, -1.0))
PLUS_OMEGA_BAR = (-1.0, -1.0, 1.0, 1.0)


def mixer_geometry(P: PlantParams, inverse=PLUS_INVERSE, forward=PLUS_FORWARD,
                   omega_bar=PLUS_OMEGA_BAR) -> MixerGeometry:
    """The mixer's data for the plant P and a four-rotor allocation (rows per rotor: the
    inverse allocation, the forward torque rows, the omega_bar signs; the paper's plus frame
    by default)."""
    kt = P.thrust_coeff
    return MixerGeometry(kt, kt * P.arm_length_m, P.torque_coeff, P.rotor_thrust_min_n / kt,
                         P.rotor_thrust_max_n / kt, *(v for row in inverse for v in row),
                         *omega_bar, tuple(forward))


@law
def mix_rotors(geo, thrust_n: float, tau0: float, tau1: float, tau2: float):
    """Eq. 2 inverted for a four-rotor geometry ``geo`` (MixerGeometry): rotor commands for
    (u_T, u_phi, u_theta, u_psi), clipped per rotor. Returns (u_T, u_phi, u_theta, u_psi,
    omega_bar, saturated) as realised by the clipped rotors (the demand when none clipped).

    Rotor i's Omega_i = (t_i a + y_i d) + (r_i b + p_i c) for its row of the inverse
    allocation and the normalised demand (a, b, c, d), clipped to [lo, hi]."""
    (kt, kt_l, ktau, lo, hi, t1, r1, p1, y1, t2, r2, p2, y2, t3, r3, p3, y3, t4, r4, p4, y4,
     o1, o2, o3, o4, fwd) = geo
    a = thrust_n / kt
    b = tau0 / kt_l
    c = tau1 / kt_l
    d = tau2 / ktau
    w1 = (t1 * a + y1 * d) + (r1 * b + p1 * c)
    w2 = (t2 * a + y2 * d) + (r2 * b + p2 * c)
    w3 = (t3 * a + y3 * d) + (r3 * b + p3 * c)
    w4 = (t4 * a + y4 * d) + (r4 * b + p4 * c)
    # omega_bar = Omega_4 + Omega_3 - ... is the same sum in both branches, of the rotors as
    # they are there; a NaN Omega is kept, and alone is not clipped
    if not (w1 < lo or w1 > hi or w2 < lo or w2 > hi or w3 < lo or w3 > hi or w4 < lo or w4 > hi):
        return thrust_n, tau0, tau1, tau2, 0.0 + o4 * w4 + o3 * w3 + o2 * w2 + o1 * w1, False
    w1 = lo if w1 < lo else (hi if w1 > hi else w1)
    w2 = lo if w2 < lo else (hi if w2 > hi else w2)
    w3 = lo if w3 < lo else (hi if w3 > hi else w3)
    w4 = lo if w4 < lo else (hi if w4 > hi else w4)
    f1, f2, f3, f4 = fwd
    ut = 0.0 + w1 + w2 + w3 + w4
    r = 0.0 + f1[0] * w1 + f2[0] * w2 + f3[0] * w3 + f4[0] * w4
    p = 0.0 + f1[1] * w1 + f2[1] * w2 + f3[1] * w3 + f4[1] * w4
    y = 0.0 + f1[2] * w1 + f2[2] * w2 + f3[2] * w3 + f4[2] * w4
    return (kt * ut, kt_l * r, kt_l * p, ktau * y, 0.0 + o4 * w4 + o3 * w3 + o2 * w2 + o1 * w1,
            True)


def mix(P: PlantParams, thrust_n: float, tau0: float, tau1: float, tau2: float):
    """:func:`mix_rotors` for the plant P: (u, saturated), u = (u_T, u_phi, u_theta, u_psi,
    omega_bar)."""
    ut, uph, uth, ups, ob, sat = mix_rotors(mixer_geometry(P), thrust_n, tau0, tau1, tau2)
    return (ut, uph, uth, ups, ob), sat


def plant_constants(P: PlantParams) -> tuple:
    """What :func:`rk4_step` reads: (1/m, g, -k_x/m, -k_y/m, -k_z/m, 1/J_x, 1/J_y, 1/J_z,
    J_y - J_z, J_z - J_x, J_x - J_y, J_r, k_phi, k_theta, k_psi). The linear drag is stored
    negated: -k_x/m v_x is then one product, not a negation and a product (a float each in
    CPython, 12 per RK4 step); the negation is exact, so the floats are the same."""
    jx, jy, jz = P.inertia_kg_m2
    return (1.0 / P.mass_kg, P.gravity_m_s2) + tuple(-k for k in P.drag_lin_over_m) + (
        1.0 / jx, 1.0 / jy, 1.0 / jz, jy - jz, jz - jx, jx - jy, P.rotor_inertia_kg_m2) \
        + tuple(P.drag_ang)


@law
def plant_deriv(c, ph: float, th: float, ps: float, vx: float, vy: float, vz: float, p: float,
                q: float, r: float, ct: float, bp: float, bq: float, br: float, jro: float,
                dx: float, dy: float, dz: float):
    """Eqs. 1a-1b at one state: (phi_ddot, theta_ddot, psi_ddot, x_ddot, y_ddot, z_ddot).
    c = plant_constants(P); ct = u_T / m; b* = torque / J + disturbance; jro = J_r omega_bar."""
    _, g, nkx, nky, nkz, ijx, ijy, ijz, a1, a2, a3, _, kp, kq, kr = c     # nk* = -k/m
    pd = (q * (r * a1 - jro) - kp * p * abs(p)) * ijx + bp
    qd = (p * (r * a2 - jro) - kq * q * abs(q)) * ijy + bq
    rd = (p * q * a3 - kr * r * abs(r)) * ijz + br
    # one assignment each: a 6-name tuple assignment would build and unpack a tuple (CPython)
    cph = cos(ph)
    sph = sin(ph)
    cth = cos(th)
    sth = sin(th)
    cps = cos(ps)
    sps = sin(ps)
    ax = nkx * vx + (cph * cps * sth + sph * sps) * ct + dx
    ay = nky * vy + (cph * sps * sth - sph * cps) * ct + dy
    az = nkz * vz + cph * cth * ct - g + dz
    return pd, qd, rd, ax, ay, az


@law
def rk4_step(c, h: float, x, u, d):
    """x(t + h) by classic RK4 for input u and disturbance d held over the step (state, input
    and disturbance layouts: module doc; c = plant_constants(P))."""
    px, py, pz, vx, vy, vz, ph, th, ps, p, q, r = x
    ut, uph, uth, ups, ob = u
    dx, dy, dz, dph, dth, dps = d
    h2 = 0.5 * h
    h6 = h / 6.0
    ct = ut * c[0]
    # terms that do not change within the step: torque/J + disturbance, gyroscopic J_r ob
    bp = uph * c[5] + dph
    bq = uth * c[6] + dth
    br = ups * c[7] + dps
    jro = c[11] * ob
    p1, q1, r1 = p, q, r
    pd1, qd1, rd1, ax1, ay1, az1 = plant_deriv(c, ph, th, ps, vx, vy, vz, p1, q1, r1, ct, bp, bq, br, jro, dx, dy, dz)
    p2, q2, r2 = p + h2 * pd1, q + h2 * qd1, r + h2 * rd1
    ph2, th2, ps2 = ph + h2 * p1, th + h2 * q1, ps + h2 * r1
    vx2, vy2, vz2 = vx + h2 * ax1, vy + h2 * ay1, vz + h2 * az1
    pd2, qd2, rd2, ax2, ay2, az2 = plant_deriv(c, ph2, th2, ps2, vx2, vy2, vz2, p2, q2, r2, ct, bp, bq, br, jro, dx, dy, dz)
    p3, q3, r3 = p + h2 * pd2, q + h2 * qd2, r + h2 * rd2
    ph3, th3, ps3 = ph + h2 * p2, th + h2 * q2, ps + h2 * r2
    vx3, vy3, vz3 = vx + h2 * ax2, vy + h2 * ay2, vz + h2 * az2
    pd3, qd3, rd3, ax3, ay3, az3 = plant_deriv(c, ph3, th3, ps3, vx3, vy3, vz3, p3, q3, r3, ct, bp, bq, br, jro, dx, dy, dz)
    p4, q4, r4 = p + h * pd3, q + h * qd3, r + h * rd3
    ph4, th4, ps4 = ph + h * p3, th + h * q3, ps + h * r3
    vx4, vy4, vz4 = vx + h * ax3, vy + h * ay3, vz + h * az3
    pd4, qd4, rd4, ax4, ay4, az4 = plant_deriv(c, ph4, th4, ps4, vx4, vy4, vz4, p4, q4, r4, ct, bp, bq, br, jro, dx, dy, dz)
    # the four slopes combined: x + h/6 (k1 + 2 (k2 + k3) + k4)
    return (px + h6 * (vx + 2.0 * (vx2 + vx3) + vx4), py + h6 * (vy + 2.0 * (vy2 + vy3) + vy4),
            pz + h6 * (vz + 2.0 * (vz2 + vz3) + vz4), vx + h6 * (ax1 + 2.0 * (ax2 + ax3) + ax4),
            vy + h6 * (ay1 + 2.0 * (ay2 + ay3) + ay4), vz + h6 * (az1 + 2.0 * (az2 + az3) + az4),
            ph + h6 * (p1 + 2.0 * (p2 + p3) + p4), th + h6 * (q1 + 2.0 * (q2 + q3) + q4),
            ps + h6 * (r1 + 2.0 * (r2 + r3) + r4), p + h6 * (pd1 + 2.0 * (pd2 + pd3) + pd4),
            q + h6 * (qd1 + 2.0 * (qd2 + qd3) + qd4), r + h6 * (rd1 + 2.0 * (rd2 + rd3) + rd4))


def deriv(x: State, u, d, P: PlantParams) -> tuple:
    """dx/dt of eqs. 1a-1b (:func:`plant_deriv` on whole tuples)."""
    c = plant_constants(P)
    ut, uph, uth, ups, ob = u
    pd, qd, rd, ax, ay, az = plant_deriv(c, x[6], x[7], x[8], x[3], x[4], x[5], x[9], x[10], x[11],
                                         ut * c[0], uph * c[5] + d[3], uth * c[6] + d[4],
                                         ups * c[7] + d[5], c[11] * ob, d[0], d[1], d[2])
    return (x[3], x[4], x[5], ax, ay, az, x[9], x[10], x[11], pd, qd, rd)


def rk4_generic(x: State, u, d, dt: float, P: PlantParams) -> tuple:
    """Classic RK4 written generically on :func:`deriv` (slow; the oracle for :func:`rk4_step`)."""
    k1 = deriv(x, u, d, P)
    k2 = deriv(tuple(a + 0.5 * dt * b for a, b in zip(x, k1)), u, d, P)
    k3 = deriv(tuple(a + 0.5 * dt * b for a, b in zip(x, k2)), u, d, P)
    k4 = deriv(tuple(a + dt * b for a, b in zip(x, k3)), u, d, P)
    return tuple(a + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4))


class Rk4Plant:
    """Fixed-step RK4 for one parameter set: the constants are bound once."""

    __slots__ = ("params", "dt", "_c", "step")

    def __init__(self, P: PlantParams, dt: float):
        self.params = P
        self.dt = dt
        self._c = c = plant_constants(P)
        # step(x, u, d), with no Python frame of its own: rk4_step with plant_deriv expanded
        self.step = partial(cpython(rk4_step), c, dt)


def hover_input(P: PlantParams) -> tuple:
    """The input that holds a level vehicle still (u_T = m g, no torque)."""
    return (P.mass_kg * P.gravity_m_s2, 0.0, 0.0, 0.0, 0.0)


@law
def tilt_rad(phi: float, theta: float) -> float:
    """Angle between body up and world up: acos(cos(phi) cos(theta))."""
    c = math.cos(phi) * math.cos(theta)
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


@law
def ground_contact(x: State, ground_z_m: float = 0.0) -> tuple[tuple, bool]:
    """Keep the vehicle on or above the ground plane; returns (state, on_ground).

    On contact the vehicle sits level-ish: downward velocity is removed, horizontal motion and
    rotation rates are stopped (friction), roll and pitch are levelled. Yaw is kept.
    """
    if x[2] > ground_z_m or (x[2] == ground_z_m and x[5] > 0.0):
        return x, False
    vz = x[5] if x[5] > 0.0 else 0.0
    return (x[0], x[1], ground_z_m, 0.0, 0.0, vz, 0.0, 0.0, x[8], 0.0, 0.0, 0.0), True
