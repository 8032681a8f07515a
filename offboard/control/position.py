"""Position loop: the ANN-TSMC of eqs. 7-12 with the attitude extraction of eq. 6, and the
model-based (eq. 9) and linear-surface sliding-mode baselines. Paper frame (ENU), Newtons.

Pure: ``step(state, meas, ref, dt) -> (cmd, state, diag)``; no clock, no I/O.

    e = eta - eta_d,  s = e_dot + alpha |e|^beta sign(e)                      (7, 8)
    ann:    u = -m (W^T phi(z) + c1 s + c2 sw(s) - g z_I),  W_dot = gamma phi s^T   (11, 12)
    mb:     u = -m (c1 s + c2 sw(s) - k/m eta_dot - g z_I - eta_d_ddot
                    + alpha beta |e|^(beta-1) e_dot)                          (9, d_hat = 0)
    linear: as mb with s = e_dot + lambda e and lambda e_dot for the surface rate term.

Then (eq. 6, ERRATA 7 and 11) u_T = |u|, phi_d = asin((u_x s_psi - u_y c_psi) / u_T),
theta_d = atan2(u_x c_psi + u_y s_psi, u_z). Output limits (not in the paper, configurable):
vertical thrust within [thrust_min, thrust_max], then the horizontal part limited by the tilt
limit and by the thrust left (vertical first, as PX4 prioritises it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .compile import law
from .rbf import RbfNetwork, RbfParams, Weights, rbf_basis, rbf_output, rbf_update
from .tsm import SWITCH_KINDS, linear_surface, surface, surface_rate_term, switch
from .types import AttitudeThrustCmd, LawDiag, PositionMeas, RefSample

VARIANTS = ("ann", "mb", "linear")
ANN, MB, LINEAR = 0, 1, 2
_ZERO3 = (0.0, 0.0, 0.0)
# NamedTuple construction without the Python-level __new__ (the laws run at 1 kHz)
_new = tuple.__new__


class PositionLawState(NamedTuple):
    weights: Weights


class PositionGains(NamedTuple):
    """Everything :func:`position_tsmc` reads (from the configuration, in PositionTsmc)."""
    variant: int                 # ANN, MB or LINEAR
    mass: float
    g: float
    k_over_m: tuple              # k_x/m, k_y/m, k_z/m the controller believes
    alpha: tuple
    beta: tuple
    c1: tuple
    c2: tuple
    e_min: float
    lam: tuple                   # the linear surface's lambda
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
def position_tsmc(gn, w0, w1, w2, z, phi, p0: float, p1: float, p2: float, v0: float, v1: float,
                  v2: float, rp0: float, rp1: float, rp2: float, rv0: float, rv1: float, rv2: float,
                  ra0: float, ra1: float, ra2: float, yaw: float, dt: float, adapt: bool):
    """One period of the position law (module doc; gains ``gn``: PositionGains). The weight
    columns w0..w2 are adapted in place; ``z`` (n_inputs) and ``phi`` (nodes) are work buffers.
    Returns (roll, pitch, u_T, s0, s1, s2, nn0, nn1, nn2, saturated, weights_changed)."""
    e0, e1, e2 = p0 - rp0, p1 - rp1, p2 - rp2                               # eq. 7
    d0, d1, d2 = v0 - rv0, v1 - rv1, v2 - rv2
    variant = gn.variant
    alpha, beta = gn.alpha, gn.beta
    if variant == LINEAR:
        lam = gn.lam
        s0 = linear_surface(e0, d0, lam[0])
        s1 = linear_surface(e1, d1, lam[1])
        s2 = linear_surface(e2, d2, lam[2])
    else:                                                                   # eq. 8
        s0 = surface(e0, d0, alpha[0], beta[0])
        s1 = surface(e1, d1, alpha[1], beta[1])
        s2 = surface(e2, d2, alpha[2], beta[2])
    anyp = False
    if variant == ANN:                                                      # eqs. 10, 11
        if gn.errors_input:
            z[0] = e0; z[1] = e1; z[2] = e2; z[3] = d0; z[4] = d1; z[5] = d2
        else:
            z[0] = p0; z[1] = p1; z[2] = p2; z[3] = v0; z[4] = v1; z[5] = v2
            z[6] = rp0; z[7] = rp1; z[8] = rp2; z[9] = rv0; z[10] = rv1; z[11] = rv2
            z[12] = ra0; z[13] = ra1; z[14] = ra2
        anyp = rbf_basis(gn.rbf, z, phi)
        if anyp:
            y0, y1, y2 = rbf_output(w0, w1, w2, phi, gn.rbf.nodes)
        else:
            y0 = y1 = y2 = 0.0       # every Gaussian underflowed (exactly zero)
        n0, n1, n2 = y0, y1, y2
    else:                                                                   # eq. 9, d_hat = 0
        km = gn.k_over_m
        if variant == MB:
            em = gn.e_min
            r0 = surface_rate_term(e0, d0, alpha[0], beta[0], em)
            r1 = surface_rate_term(e1, d1, alpha[1], beta[1], em)
            r2 = surface_rate_term(e2, d2, alpha[2], beta[2], em)
        else:
            lam = gn.lam
            r0, r1, r2 = lam[0] * d0, lam[1] * d1, lam[2] * d2
        y0 = -km[0] * v0 - ra0 + r0
        y1 = -km[1] * v1 - ra1 + r1
        y2 = -km[2] * v2 - ra2 + r2
        n0 = n1 = n2 = 0.0
    c1, c2, m, kind, inv = gn.c1, gn.c2, gn.mass, gn.switch_kind, gn.inv_eps
    ux = -m * (y0 + c1[0] * s0 + c2[0] * switch(kind, s0, inv))
    uy = -m * (y1 + c1[1] * s1 + c2[1] * switch(kind, s1, inv))
    uz = -m * (y2 + c1[2] * s2 + c2[2] * switch(kind, s2, inv) - gn.g)
    if variant == ANN and gn.feedforward:
        km = gn.k_over_m
        ux += m * (ra0 + km[0] * rv0)
        uy += m * (ra1 + km[1] * rv1)
        uz += m * (ra2 + km[2] * rv2)
    sat = False
    if gn.limited or uz < gn.thrust_min:
        ux, uy, uz, sat = limit_thrust_vector(ux, uy, uz, gn.thrust_min, gn.thrust_max,
                                              gn.tilt_max, gn.xy_margin)
    roll, pitch, ut = thrust_vector_to_attitude(ux, uy, uz, yaw)           # eq. 6
    changed = False
    if variant == ANN and adapt and not (sat and gn.freeze_when_saturated):  # eq. 12
        changed = rbf_update(gn.rbf, w0, w1, w2, phi, anyp, s0, s1, s2, dt)
    return roll, pitch, ut, s0, s1, s2, n0, n1, n2, sat, changed


class PositionTsmc:
    """The position sliding-mode law; ``variant`` is 'ann' (the paper), 'mb' or 'linear'."""

    def __init__(self, cfg, vehicle, variant: str = "ann", linear_lambda=(2.0, 2.0, 2.0)):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}")
        self.variant = variant
        self.mass = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        r = cfg.rbf
        self.rbf = RbfNetwork.from_config(r, literal_sign=cfg.literal_signs)
        self.errors_input = r.input == "errors"
        self.freeze_when_saturated = r.freeze_when_saturated
        self.tilt_max = cfg.tilt_max_rad
        self.thrust_min = cfg.thrust_min_n
        self.thrust_max = cfg.thrust_max_n if cfg.thrust_max_n is not None else vehicle.thrust_max_n
        self.xy_margin = cfg.thrust_xy_margin_n
        limited = self.tilt_max is not None or self.thrust_max != math.inf or self.thrust_min > 0.0
        self.gains = PositionGains(
            VARIANTS.index(variant), self.mass, self.g,
            tuple(k / vehicle.mass_kg for k in vehicle.drag_lin_n_s_m), tuple(cfg.alpha),
            tuple(cfg.beta), tuple(cfg.c1), tuple(cfg.c2), cfg.e_min, tuple(linear_lambda),
            SWITCH_KINDS[cfg.switching], 0.0 if cfg.switching == "sign" else 1.0 / cfg.eps,
            self.errors_input, self.freeze_when_saturated, limited,
            math.nan if self.tilt_max is None else float(self.tilt_max), float(self.thrust_min),
            float(self.thrust_max), float(self.xy_margin), self.rbf.params,
            bool(cfg.feedforward))

    def initial_state(self) -> PositionLawState:
        return PositionLawState(self.rbf.zero_weights())

    def reset(self, state: PositionLawState | None = None) -> PositionLawState:
        """Like PX4's resetIntegral(): forget what was learnt (zero weights)."""
        return self.initial_state()

    def hover_cmd(self, yaw: float) -> AttitudeThrustCmd:
        return AttitudeThrustCmd(0.0, 0.0, yaw, self.mass * self.g, 0.0)

    def step(self, state: PositionLawState, meas: PositionMeas, ref: RefSample, dt: float,
             adapt: bool = True):
        """One control period. ``adapt=False`` freezes the weights (e.g. on the ground)."""
        p, v, _ = meas
        pd, vd, ad, yaw, yaw_rate = ref
        w = state[0]
        cols = [list(w[0]), list(w[1]), list(w[2])]
        rn = self.rbf.params
        roll, pitch, ut, s0, s1, s2, n0, n1, n2, sat, changed = position_tsmc(
            self.gains, cols[0], cols[1], cols[2], [0.0] * rn.n_inputs, [0.0] * rn.nodes,
            p[0], p[1], p[2], v[0], v[1], v[2], pd[0], pd[1], pd[2], vd[0], vd[1], vd[2],
            ad[0], ad[1], ad[2], yaw, dt, adapt)
        if changed:
            state = _new(PositionLawState, ((tuple(cols[0]), tuple(cols[1]), tuple(cols[2])),))
        cmd = _new(AttitudeThrustCmd, (roll, pitch, yaw, ut, yaw_rate))
        return cmd, state, _new(LawDiag, ((s0, s1, s2), (n0, n1, n2), sat))
