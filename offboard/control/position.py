"""Position loop: the ANN-TSMC of eqs. 7-12 with the attitude extraction of eq. 6, and the
model-based (eq. 9) and linear-surface sliding-mode baselines. Paper frame (ENU), Newtons.

Pure: ``step(state, meas, ref, dt) -> (cmd, state, diag)``; no clock, no I/O.

    e = eta - eta_d,  s = e_dot + alpha |e|^beta sign(e)                      (7, 8)
    ann:    u = -m (W^T phi(z) + c1 s + c2 sw(s) - g z_I),  W_dot = gamma phi s^T   (11, 12)
    mb:     u = -m (c1 s + c2 sw(s) - k/m eta_dot - g z_I - eta_d_ddot
                    + alpha beta |e|^(beta-1) e_dot)                          (9, d_hat = 0)
    linear: as mb with s = e_dot + lambda e and lambda e_dot for the surface rate term.
    ntsm:   as mb with the non-singular surface s = e + (1/b) sig(e_dot)^(p/q) and
            (b q/p) sig(e_dot)^(2-p/q) for the rate term (ntsm.py, Feng, Yu, Man 2002).

Then (eq. 6, ERRATA 7 and 11) u_T = |u|, phi_d = asin((u_x s_psi - u_y c_psi) / u_T),
theta_d = atan2(u_x c_psi + u_y s_psi, u_z). Output limits (not in the paper, configurable):
vertical thrust within [thrust_min, thrust_max], then the horizontal part limited by the tilt
limit and by the thrust left (vertical first, as PX4 prioritises it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .compile import cpython_fields, law
from .ntsm import ntsm_rate_term, ntsm_surface
from .rbf import LawBuffers, RbfNetwork, RbfParams, Weights, rbf_output, rbf_phi, rbf_scale, rbf_update
from .tsm import linear_surface, surface_rate_term, surfaces, switch_constants, switches
from .types import AttitudeThrustCmd, Law, LawDiag, PositionMeas, RefSample

VARIANTS = ("ann", "mb", "linear", "ntsm")
ANN, MB, LINEAR, NTSM = 0, 1, 2, 3
_ZERO3 = (0.0, 0.0, 0.0)
# NamedTuple construction without the Python-level __new__ (the laws run at 1 kHz)
_new = tuple.__new__


class PositionLawState(NamedTuple):
    weights: Weights


class PositionGains(NamedTuple):
    """Everything :func:`position_tsmc` reads (from the configuration, in PositionTsmc)."""
    variant: int                 # ANN, MB, LINEAR or NTSM
    mass: float
    g: float
    k_over_m: tuple              # k_x/m, k_y/m, k_z/m the controller believes
    alpha: tuple
    beta: tuple
    c1: tuple
    c2: tuple
    e_min: float
    lam: tuple                   # the linear surface's lambda
    ntsm_beta: tuple             # the ntsm surface's beta (ntsm.py)
    ntsm_pq: float               # and its p/q
    switch_kind: int             # SWITCH_KINDS
    inv_eps: float
    errors_input: bool
    freeze_when_saturated: bool
    limited: bool                # some output limit is configured
    tilt_max: float              # nan: no tilt limit
    thrust_min: float
    thrust_max: float
    xy_margin: float
    rbf: RbfParams
    feedforward: bool = False    # ANN: add m a_d + k v_d (the reference's model force)


@law
def thrust_vector_to_attitude(ux: float, uy: float, uz: float, yaw: float) -> tuple[float, float, float]:
    """Eq. 6: (roll, pitch, u_T) that realise the thrust vector u for the yaw ``yaw``."""
    ut = math.sqrt(ux * ux + uy * uy + uz * uz)
    if ut <= 0.0:
        return 0.0, 0.0, 0.0
    cy = math.cos(yaw)
    sy = math.sin(yaw)
    a = (ux * sy - uy * cy) / ut
    roll = math.asin(1.0 if a > 1.0 else (-1.0 if a < -1.0 else a))
    pitch = math.atan2(ux * cy + uy * sy, uz)
    return roll, pitch, ut


def attitude_to_thrust_vector(roll: float, pitch: float, yaw: float, ut: float) -> tuple[float, float, float]:
    """Eq. 3, the inverse of eq. 6: u = u_T R(phi, theta, psi) e_3."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return ((cr * cy * sp + sr * sy) * ut, (cr * sy * sp - sr * cy) * ut, cr * cp * ut)


@law
def limit_thrust_vector(ux: float, uy: float, uz: float, thrust_min: float, thrust_max: float,
                        tilt_max, xy_margin: float = 0.0) -> tuple[float, float, float, bool]:
    """Vertical thrust into [thrust_min, thrust_max] (keeping ``xy_margin`` of horizontal
    thrust available, like PX4's MPC_THR_XY_MARG), then the horizontal part limited by the
    tilt limit (None or nan: none) and by the thrust left."""
    sat = False
    h2 = ux * ux + uy * uy
    vmax = thrust_max
    if xy_margin > 0.0 and thrust_max != math.inf:
        m = math.sqrt(h2)
        if xy_margin < m:
            m = xy_margin
        t = thrust_max * thrust_max - m * m
        vmax = math.sqrt(t if not (0.0 > t) else 0.0)     # max(t, 0.0)
    if uz < thrust_min:
        uz, sat = thrust_min, True
    elif uz > vmax:
        uz, sat = vmax, True
    hmax2 = math.inf
    if tilt_max is not None and tilt_max == tilt_max:
        t = uz * math.tan(tilt_max)
        hmax2 = t * t
    if thrust_max != math.inf:
        rest = thrust_max * thrust_max - uz * uz
        if rest < hmax2:
            hmax2 = rest if rest > 0.0 else 0.0
    if h2 > hmax2:
        f = math.sqrt(hmax2 / h2)
        ux *= f
        uy *= f
        sat = True
    return ux, uy, uz, sat


@law
def surface_rate_terms(gn, e0: float, e1: float, e2: float, d0: float, d1: float, d2: float):
    """The model-based laws' d/dt of the surface's error term: alpha beta |e|^(beta-1) e_dot
    (mb, eqs. 9, 17), lambda e_dot (linear) or (beta q/p) sig(e_dot)^(2-p/q) (ntsm)."""
    if gn.variant == MB:
        a, b, em = gn.alpha, gn.beta, gn.e_min
        return (surface_rate_term(e0, d0, a[0], b[0], em), surface_rate_term(e1, d1, a[1], b[1], em),
                surface_rate_term(e2, d2, a[2], b[2], em))
    if gn.variant == NTSM:
        nb, pq = gn.ntsm_beta, gn.ntsm_pq
        return ntsm_rate_term(d0, nb[0], pq), ntsm_rate_term(d1, nb[1], pq), ntsm_rate_term(d2, nb[2], pq)
    lam = gn.lam
    return lam[0] * d0, lam[1] * d1, lam[2] * d2


@law
def tsmc_core(gn, w0, w1, w2, z, phi, e0, e1, e2, d0, d1, d2, x0, x1, x2, x3, x4, x5,
              r0, r1, r2, r3, r4, r5, r6, r7, r8, m0, m1, m2):
    """What both sliding-mode laws share, per axis: the surface s (eqs. 8, 16; the linear
    baseline: s = e_dot + lambda e; ntsm: s = e + (1/beta) sig(e_dot)^(p/q)), then y = the
    network's W^T phi(z) (ann, eqs. 10, 18, on the input z = (e, e_dot) for ``errors``, the
    state x0..x5 and the reference r0..r8 for ``full``; y = 0 where every Gaussian
    underflowed) or the model term m plus the surface rate term (mb, linear, ntsm), then
    q = y + c1 s + c2 sw(s) (eqs. 9, 11, 17, 19 before the -m or -J factor).
    Returns (s0, s1, s2, q0, q1, q2, nn0, nn1, nn2, any phi)."""
    variant = gn.variant
    if variant == LINEAR:
        lam = gn.lam
        s0, s1, s2 = linear_surface(e0, d0, lam[0]), linear_surface(e1, d1, lam[1]), linear_surface(e2, d2, lam[2])
    elif variant == NTSM:
        nb, pq = gn.ntsm_beta, gn.ntsm_pq
        s0, s1, s2 = ntsm_surface(e0, d0, nb[0], pq), ntsm_surface(e1, d1, nb[1], pq), ntsm_surface(e2, d2, nb[2], pq)
    else:
        s0, s1, s2 = surfaces(e0, e1, e2, d0, d1, d2, gn.alpha, gn.beta)
    anyp = False
    y0 = y1 = y2 = 0.0
    if variant == ANN:
        rn = gn.rbf
        unit = rn.unit
        # z filled in input order; zs (rbf_phi's s1) the inputs' sum in that order, as
        # rbf_basis sums: here while filling when they are unscaled, else rbf_scale's
        zs = 0.0
        if gn.errors_input:
            z[0] = e0; z[1] = e1; z[2] = e2; z[3] = d0; z[4] = d1; z[5] = d2
            if unit:
                zs = 0.0 + e0 + e1 + e2 + d0 + d1 + d2
        else:
            z[0] = x0; z[1] = x1; z[2] = x2; z[3] = x3; z[4] = x4; z[5] = x5
            z[6] = r0; z[7] = r1; z[8] = r2; z[9] = r3; z[10] = r4; z[11] = r5
            z[12] = r6; z[13] = r7; z[14] = r8
            if unit:
                zs = (0.0 + x0 + x1 + x2 + x3 + x4 + x5 + r0 + r1 + r2 + r3 + r4 + r5 + r6
                      + r7 + r8)
        if not unit:
            zs = rbf_scale(rn, z)
        anyp = rbf_phi(rn, z, zs, phi)
        if anyp:
            y0, y1, y2 = rbf_output(w0, w1, w2, phi)
        n0, n1, n2 = y0, y1, y2
    else:                                                                   # d_hat = 0
        k0, k1, k2 = surface_rate_terms(gn, e0, e1, e2, d0, d1, d2)
        y0, y1, y2 = m0 + k0, m1 + k1, m2 + k2
        n0 = n1 = n2 = 0.0
    c1, c2 = gn.c1, gn.c2
    sw0, sw1, sw2 = switches(gn.switch_kind, s0, s1, s2, gn.inv_eps)
    return (s0, s1, s2, y0 + c1[0] * s0 + c2[0] * sw0, y1 + c1[1] * s1 + c2[1] * sw1,
            y2 + c1[2] * s2 + c2[2] * sw2, n0, n1, n2, anyp)


@law
def position_tsmc(gn, w0, w1, w2, z, phi, p0: float, p1: float, p2: float, v0: float, v1: float,
                  v2: float, rp0: float, rp1: float, rp2: float, rv0: float, rv1: float, rv2: float,
                  ra0: float, ra1: float, ra2: float, yaw: float, dt: float, adapt: bool):
    """One period of the position law (module doc; gains ``gn``: PositionGains). The weight
    columns w0..w2 are adapted in place; ``z`` (n_inputs) and ``phi`` (nodes) are work buffers.
    Returns (roll, pitch, u_T, s0, s1, s2, nn0, nn1, nn2, saturated, weights_changed)."""
    e0, e1, e2 = p0 - rp0, p1 - rp1, p2 - rp2                               # eq. 7
    d0, d1, d2 = v0 - rv0, v1 - rv1, v2 - rv2
    km = gn.k_over_m
    m0 = m1 = m2 = 0.0                   # the ann variant has no model term
    if gn.variant != ANN:                # model term of eq. 9: -k/m eta_dot - eta_d_ddot
        m0, m1, m2 = -km[0] * v0 - ra0, -km[1] * v1 - ra1, -km[2] * v2 - ra2
    s0, s1, s2, q0, q1, q2, n0, n1, n2, anyp = tsmc_core(
        gn, w0, w1, w2, z, phi, e0, e1, e2, d0, d1, d2, p0, p1, p2, v0, v1, v2, rp0, rp1, rp2,
        rv0, rv1, rv2, ra0, ra1, ra2, m0, m1, m2)
    m = gn.mass
    nm = -m                              # once, not a negated float per axis
    ux, uy, uz = nm * q0, nm * q1, nm * (q2 - gn.g)
    if gn.variant == ANN and gn.feedforward:      # the reference's model force (not in the paper)
        ux += m * (ra0 + km[0] * rv0)
        uy += m * (ra1 + km[1] * rv1)
        uz += m * (ra2 + km[2] * rv2)
    sat = False
    if gn.limited or uz < gn.thrust_min:
        ux, uy, uz, sat = limit_thrust_vector(ux, uy, uz, gn.thrust_min, gn.thrust_max,
                                              gn.tilt_max, gn.xy_margin)
    roll, pitch, ut = thrust_vector_to_attitude(ux, uy, uz, yaw)           # eq. 6
    changed = False                      # the adaptive law (eq. 12), unless frozen
    if adapt and gn.variant == ANN and not (sat and gn.freeze_when_saturated):
        changed = rbf_update(gn.rbf, w0, w1, w2, phi, anyp, s0, s1, s2, dt)
    return roll, pitch, ut, s0, s1, s2, n0, n1, n2, sat, changed


class PositionTsmc(Law):
    """The position sliding-mode law; ``variant`` is 'ann' (the paper), 'mb', 'linear' or
    'ntsm' (``ntsm`` = (beta per axis, p/q))."""

    def __init__(self, cfg, vehicle, variant: str = "ann", linear_lambda=(2.0, 2.0, 2.0),
                 ntsm=((1.7, 1.7, 1.7), 5.0 / 3.0)):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}")
        self.variant = variant
        self.mass = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        r = cfg.rbf
        self.rbf = RbfNetwork.from_config(r, literal_sign=cfg.literal_signs)
        self.buffers = LawBuffers(self.rbf.n_inputs, self.rbf.nodes)
        tilt, tmin = cfg.tilt_max_rad, cfg.thrust_min_n
        tmax = cfg.thrust_max_n if cfg.thrust_max_n is not None else vehicle.thrust_max_n
        self.gains = PositionGains(
            VARIANTS.index(variant), self.mass, self.g,
            tuple(k / vehicle.mass_kg for k in vehicle.drag_lin_n_s_m), tuple(cfg.alpha),
            tuple(cfg.beta), tuple(cfg.c1), tuple(cfg.c2), cfg.e_min, tuple(linear_lambda),
            tuple(float(b) for b in ntsm[0]), float(ntsm[1]),
            *switch_constants(cfg.switching, cfg.eps),
            r.input == "errors", r.freeze_when_saturated,
            tilt is not None or tmax != math.inf or tmin > 0.0,
            math.nan if tilt is None else float(tilt), float(tmin), float(tmax),
            float(cfg.thrust_xy_margin_n), self.rbf.params, bool(cfg.feedforward))
        self.gains_slots = cpython_fields(self.gains)   # as step() and sim.py pass them (slot reads)

    def initial_state(self) -> PositionLawState:
        return PositionLawState(self.rbf.zero_weights())

    def step(self, state: PositionLawState, meas: PositionMeas, ref: RefSample, dt: float,
             adapt: bool = True):
        """One control period. ``adapt=False`` freezes the weights (e.g. on the ground)."""
        (p0, p1, p2), (v0, v1, v2), _ = meas
        (rp0, rp1, rp2), (rv0, rv1, rv2), (ra0, ra1, ra2), yaw, yaw_rate = ref
        b = self.buffers
        w = state[0]
        if w is not b.holds:         # copy-on-write (rbf.LawBuffers)
            b.load(w)
        b.holds = None
        roll, pitch, ut, s0, s1, s2, n0, n1, n2, sat, changed = position_tsmc(
            self.gains_slots, b.w0, b.w1, b.w2, b.z, b.phi, p0, p1, p2, v0, v1, v2, rp0, rp1, rp2,
            rv0, rv1, rv2, ra0, ra1, ra2, yaw, dt, adapt)
        if changed:
            w = (tuple(b.w0), tuple(b.w1), tuple(b.w2))
            state = _new(PositionLawState, (w,))
        b.holds = w
        cmd = _new(AttitudeThrustCmd, (roll, pitch, yaw, ut, yaw_rate))
        return cmd, state, _new(LawDiag, ((s0, s1, s2), (n0, n1, n2), sat))
