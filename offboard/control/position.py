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

from .ntsm import ntsm_rate_term, ntsm_surface
from .rbf import RbfNetwork, Weights
from .tsm import make_switch
from .types import AttitudeThrustCmd, LawDiag, PositionMeas, RefSample

VARIANTS = ("ann", "mb", "linear", "ntsm")
_ZERO3 = (0.0, 0.0, 0.0)
# NamedTuple construction without the Python-level __new__ (the laws run at 1 kHz)
_new = tuple.__new__


class PositionLawState(NamedTuple):
    weights: Weights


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


def limit_thrust_vector(ux: float, uy: float, uz: float, thrust_min: float, thrust_max: float,
                        tilt_max: float | None, xy_margin: float = 0.0) -> tuple[float, float, float, bool]:
    """Vertical thrust into [thrust_min, thrust_max] (keeping ``xy_margin`` of horizontal
    thrust available, like PX4's MPC_THR_XY_MARG), then the horizontal part limited by the
    tilt limit and by the thrust left."""
    sat = False
    h2 = ux * ux + uy * uy
    vmax = thrust_max
    if xy_margin > 0.0 and thrust_max != math.inf:
        m = min(math.sqrt(h2), xy_margin)
        vmax = math.sqrt(max(thrust_max * thrust_max - m * m, 0.0))
    if uz < thrust_min:
        uz, sat = thrust_min, True
    elif uz > vmax:
        uz, sat = vmax, True
    hmax2 = math.inf
    if tilt_max is not None:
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


class PositionTsmc:
    """The position sliding-mode law; ``variant`` is 'ann' (the paper), 'mb', 'linear' or
    'ntsm' (``ntsm`` = (beta per axis, p/q))."""

    def __init__(self, cfg, vehicle, variant: str = "ann", linear_lambda=(2.0, 2.0, 2.0),
                 ntsm=((1.7, 1.7, 1.7), 5.0 / 3.0)):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}")
        self.variant = variant
        self.mass = vehicle.mass_kg
        self.g = vehicle.gravity_m_s2
        self.k_over_m = tuple(k / vehicle.mass_kg for k in vehicle.drag_lin_n_s_m)
        self.alpha = tuple(cfg.alpha)
        self.beta = tuple(cfg.beta)
        self.c1 = tuple(cfg.c1)
        self.c2 = tuple(cfg.c2)
        self.e_min = cfg.e_min
        self.lam = tuple(linear_lambda)
        self.ntsm_beta, self.ntsm_pq = tuple(ntsm[0]), float(ntsm[1])
        self.switch = make_switch(cfg.switching, cfg.eps)
        self._sign = cfg.switching == "sign"
        r = cfg.rbf
        self.rbf = RbfNetwork(r.nodes, r.input_dim, r.centres(), r.width, r.expanded_scale(),
                              r.gamma, r.leakage, r.weight_bound, literal_sign=cfg.literal_signs,
                              e_modification=r.e_modification)
        self.errors_input = r.input == "errors"
        self.freeze_when_saturated = r.freeze_when_saturated
        self.tilt_max = cfg.tilt_max_rad
        self.thrust_min = cfg.thrust_min_n
        self.thrust_max = cfg.thrust_max_n if cfg.thrust_max_n is not None else vehicle.thrust_max_n
        self.xy_margin = cfg.thrust_xy_margin_n
        self._limited = (self.tilt_max is not None or self.thrust_max != math.inf
                         or self.thrust_min > 0.0)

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
        e0, e1, e2 = p[0] - pd[0], p[1] - pd[1], p[2] - pd[2]
        d0, d1, d2 = v[0] - vd[0], v[1] - vd[1], v[2] - vd[2]
        alpha, beta = self.alpha, self.beta
        variant = self.variant
        if variant == "linear":
            lam = self.lam
            s0, s1, s2 = d0 + lam[0] * e0, d1 + lam[1] * e1, d2 + lam[2] * e2
        elif variant == "ntsm":
            nb, pq = self.ntsm_beta, self.ntsm_pq
            s0, s1, s2 = ntsm_surface(e0, d0, nb[0], pq), ntsm_surface(e1, d1, nb[1], pq), ntsm_surface(e2, d2, nb[2], pq)
        else:
            s0 = d0 + (alpha[0] * e0 ** beta[0] if e0 > 0.0 else (-alpha[0] * (-e0) ** beta[0] if e0 < 0.0 else 0.0))
            s1 = d1 + (alpha[1] * e1 ** beta[1] if e1 > 0.0 else (-alpha[1] * (-e1) ** beta[1] if e1 < 0.0 else 0.0))
            s2 = d2 + (alpha[2] * e2 ** beta[2] if e2 > 0.0 else (-alpha[2] * (-e2) ** beta[2] if e2 < 0.0 else 0.0))
        w = state[0]
        phi = None
        if variant == "ann":
            z = (e0, e1, e2, d0, d1, d2) if self.errors_input else p + v + pd + vd + ad
            phi = self.rbf.basis(z)
            if phi is not self.rbf._zeros and any(phi):
                y0, y1, y2 = RbfNetwork.output(w, phi)
                nn = (y0, y1, y2)
            else:
                y0 = y1 = y2 = 0.0       # every Gaussian underflowed (exactly zero)
                nn = _ZERO3
        else:
            km = self.k_over_m
            if variant == "mb":
                em = self.e_min
                r0 = alpha[0] * beta[0] * max(abs(e0), em) ** (beta[0] - 1.0) * d0
                r1 = alpha[1] * beta[1] * max(abs(e1), em) ** (beta[1] - 1.0) * d1
                r2 = alpha[2] * beta[2] * max(abs(e2), em) ** (beta[2] - 1.0) * d2
            elif variant == "ntsm":
                r0, r1, r2 = ntsm_rate_term(d0, nb[0], pq), ntsm_rate_term(d1, nb[1], pq), ntsm_rate_term(d2, nb[2], pq)
            else:
                lam = self.lam
                r0, r1, r2 = lam[0] * d0, lam[1] * d1, lam[2] * d2
            y0 = -km[0] * v[0] - ad[0] + r0
            y1 = -km[1] * v[1] - ad[1] + r1
            y2 = -km[2] * v[2] - ad[2] + r2
            nn = _ZERO3
        sw, c1, c2, m = self.switch, self.c1, self.c2, self.mass
        if self._sign:       # sign(s) inlined: the paper's switching function
            w0 = 1.0 if s0 > 0.0 else (-1.0 if s0 < 0.0 else 0.0)
            w1 = 1.0 if s1 > 0.0 else (-1.0 if s1 < 0.0 else 0.0)
            w2 = 1.0 if s2 > 0.0 else (-1.0 if s2 < 0.0 else 0.0)
        else:
            w0, w1, w2 = sw(s0), sw(s1), sw(s2)
        ux = -m * (y0 + c1[0] * s0 + c2[0] * w0)
        uy = -m * (y1 + c1[1] * s1 + c2[1] * w1)
        uz = -m * (y2 + c1[2] * s2 + c2[2] * w2 - self.g)
        sat = False
        if self._limited or uz < self.thrust_min:
            ux, uy, uz, sat = limit_thrust_vector(ux, uy, uz, self.thrust_min, self.thrust_max,
                                                  self.tilt_max, self.xy_margin)
        roll, pitch, ut = thrust_vector_to_attitude(ux, uy, uz, yaw)
        cmd = _new(AttitudeThrustCmd, (roll, pitch, yaw, ut, yaw_rate))
        s = (s0, s1, s2)
        if phi is not None and adapt and not (sat and self.freeze_when_saturated):
            w2 = self.rbf.update(w, phi, s, dt)
            if w2 is not w:
                state = _new(PositionLawState, (w2,))
        return cmd, state, _new(LawDiag, (s, nn, sat))
