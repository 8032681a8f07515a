"""Attitude loop: the ANN-TSMC of eqs. 15-20, the model-based TSMC of eq. 17 and a
linear-surface SMC, with a command filter that supplies the reference derivatives (ERRATA 4).

Pure: ``step(state, meas, cmd, dt) -> (torque_nm, state, diag)``.

    e = xi - xi_d (raw reference; yaw wrapped),  e_dot = xi_dot - xi_d_dot (filtered)
    s = e_dot + alpha |e|^beta sign(e)                                        (15, 16)
    ann: u = -J (W^T phi(z) + c1 s + c2 sw(s)),  W_dot = gamma phi s^T         (19, 20)
    mb:  u = -J (c1 s + c2 sw(s) + f_xi(xi, xi_dot) - xi_d_ddot
                 + alpha beta |e|^(beta-1) e_dot)                             (17, d_hat = 0)
    linear: as mb with s = e_dot + lambda e.
    ntsm: as mb with s = e + (1/b) sig(e_dot)^(p/q) (ntsm.py, Feng, Yu, Man 2002).
    mb, linear and ntsm feed xi_d_ddot forward unless ``accel_feedforward`` is off.

f_xi omits the gyroscopic J_r term (it needs rotor speeds the law does not see; ~1e-6 N m).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .ntsm import ntsm_rate_term, ntsm_surface
from .rbf import RbfNetwork, Weights
from .tsm import make_switch
from .types import AttitudeMeas, AttitudeThrustCmd, LawDiag

VARIANTS = ("ann", "mb", "linear", "ntsm")
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_ZERO3 = (0.0, 0.0, 0.0)
_new = tuple.__new__   # NamedTuple construction without the Python-level __new__


def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


class CommandFilter:
    """Critically damped second-order command filter with rate feed-forward, exact (ZOH).

    x_ddot = w^2 (u - x) + 2 w (r - x_dot): x follows u (and the ramp of rate r) with no
    overshoot. It returns the filtered reference, its rate and its acceleration. The state is
    a plain (x, x_dot) pair per axis, so the filter is pure and batchable.
    """

    __slots__ = ("omega", "_dt", "_m")

    def __init__(self, omega_rad_s: float):
        self.omega = float(omega_rad_s)
        self._dt = None
        self._m = None

    def _matrix(self, dt: float):
        if dt != self._dt:
            w = self.omega
            ex = math.exp(-w * dt)
            self._m = (ex * (1.0 + w * dt), ex * dt, -ex * w * w * dt, ex * (1.0 - w * dt))
            self._dt = dt
        return self._m

    def step(self, x: float, xd: float, u: float, rate: float, dt: float):
        """Advance one period with input u (held) and rate feed-forward ``rate``.

        Returns (x, x_dot, x_ddot) at the end of the period.
        """
        m00, m01, m10, m11 = self._matrix(dt)
        de = x - u
        dr = xd - rate
        de, dr = m00 * de + m01 * dr, m10 * de + m11 * dr
        w = self.omega
        return de + u + rate * dt, dr + rate, -w * w * de - 2.0 * w * dr


class AttitudeLawState(NamedTuple):
    weights: Weights
    # command filter (x, x_dot) for roll, pitch, yaw; yaw x is unwrapped (continuous)
    filt: tuple[float, float, float, float, float, float]
    primed: bool    # the filter was initialised on the first reference


class AttitudeTsmc:
    """The attitude sliding-mode law; ``variant`` is 'ann' (the paper), 'mb', 'linear' or
    'ntsm' (``ntsm`` = (beta per axis, p/q)).

    ``airframe`` supplies the inertia J (and drag, for 'mb') the law believes.
    """

    def __init__(self, cfg, airframe, variant: str = "ann", linear_lambda=(2.0, 2.0, 2.0),
                 ntsm=((1.7, 1.7, 1.7), 5.0 / 3.0), accel_feedforward: bool = True):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}")
        self.variant = variant
        self.J = tuple(airframe.inertia_kg_m2)
        self.k_ang = tuple(airframe.drag_ang_n_s_rad)
        self.alpha = tuple(cfg.alpha)
        self.beta = tuple(cfg.beta)
        self.c1 = tuple(cfg.c1)
        self.c2 = tuple(cfg.c2)
        self.e_min = cfg.e_min
        self.lam = tuple(linear_lambda)
        self.ntsm_beta, self.ntsm_pq = tuple(ntsm[0]), float(ntsm[1])
        self.accel_ff = bool(accel_feedforward)
        self.switch = make_switch(cfg.switching, cfg.eps)
        self._sign = cfg.switching == "sign"
        r = cfg.rbf
        self.rbf = RbfNetwork(r.nodes, r.input_dim, r.centres(), r.width, r.expanded_scale(),
                              r.gamma, r.leakage, r.weight_bound, literal_sign=cfg.literal_signs,
                              e_modification=r.e_modification)
        self.errors_input = r.input == "errors"
        self.freeze_when_saturated = r.freeze_when_saturated
        self.filter = CommandFilter(cfg.command_filter_rad_s)
        w = self.filter.omega
        self._w2 = (w * w, 2.0 * w)
        self._fdt = None
        self._fm = None
        self.torque_max = tuple(cfg.torque_max_nm) if cfg.torque_max_nm is not None else None

    def initial_state(self) -> AttitudeLawState:
        return AttitudeLawState(self.rbf.zero_weights(), (0.0,) * 6, False)

    def reset(self, state: AttitudeLawState | None = None) -> AttitudeLawState:
        return self.initial_state()

    def step(self, state: AttitudeLawState, meas: AttitudeMeas, cmd: AttitudeThrustCmd,
             dt: float, adapt: bool = True):
        xi, xid = meas
        rd, pd, yd, _, yaw_rate = cmd
        f = state[1]
        if not state[2]:
            f = (rd, 0.0, pd, 0.0, yd, 0.0)
        # command filter, three axes (CommandFilter.step inlined); yaw unwrapped next to
        # the filter's continuous yaw, with the yaw-rate feed-forward
        if dt != self._fdt:
            self._fm = self.filter._matrix(dt)
            self._fdt = dt
        m00, m01, m10, m11 = self._fm
        w2, w_2 = self._w2
        yd_u = f[4] + ((yd - f[4] + _PI) % _TWO_PI - _PI)
        a, b = f[0] - rd, f[1]
        a, b = m00 * a + m01 * b, m10 * a + m11 * b
        fr, fr_d, fr_dd = a + rd, b, -w2 * a - w_2 * b
        a, b = f[2] - pd, f[3]
        a, b = m00 * a + m01 * b, m10 * a + m11 * b
        fp, fp_d, fp_dd = a + pd, b, -w2 * a - w_2 * b
        a, b = f[4] - yd_u, f[5] - yaw_rate
        a, b = m00 * a + m01 * b, m10 * a + m11 * b
        fy, fy_d, fy_dd = a + yd_u + yaw_rate * dt, b + yaw_rate, -w2 * a - w_2 * b
        e0 = xi[0] - rd
        e1 = xi[1] - pd
        e2 = (xi[2] - yd + _PI) % _TWO_PI - _PI      # wrap_pi, inlined
        d0, d1, d2 = xid[0] - fr_d, xid[1] - fp_d, xid[2] - fy_d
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
        wts = state[0]
        phi = None
        if variant == "ann":
            if self.errors_input:
                z = (e0, e1, e2, d0, d1, d2)
            else:
                z = xi + xid + (rd, pd, yd, fr_d, fp_d, fy_d, fr_dd, fp_dd, fy_dd)
            phi = self.rbf.basis(z)
            if phi is not self.rbf._zeros and any(phi):
                y0, y1, y2 = RbfNetwork.output(wts, phi)
                nn = (y0, y1, y2)
            else:
                y0 = y1 = y2 = 0.0       # every Gaussian underflowed (exactly zero)
                nn = _ZERO3
        else:
            J, k = self.J, self.k_ang
            p, q, r = xid
            f0 = (q * r * (J[1] - J[2]) - k[0] * p * abs(p)) / J[0]
            f1 = (p * r * (J[2] - J[0]) - k[1] * q * abs(q)) / J[1]
            f2 = (p * q * (J[0] - J[1]) - k[2] * r * abs(r)) / J[2]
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
            if self.accel_ff:
                y0, y1, y2 = f0 - fr_dd + r0, f1 - fp_dd + r1, f2 - fy_dd + r2
            else:
                y0, y1, y2 = f0 + r0, f1 + r1, f2 + r2
            nn = _ZERO3
        sw, c1, c2, J = self.switch, self.c1, self.c2, self.J
        if self._sign:       # sign(s) inlined: the paper's switching function
            w0 = 1.0 if s0 > 0.0 else (-1.0 if s0 < 0.0 else 0.0)
            w1 = 1.0 if s1 > 0.0 else (-1.0 if s1 < 0.0 else 0.0)
            w2 = 1.0 if s2 > 0.0 else (-1.0 if s2 < 0.0 else 0.0)
        else:
            w0, w1, w2 = sw(s0), sw(s1), sw(s2)
        t0 = -J[0] * (y0 + c1[0] * s0 + c2[0] * w0)
        t1 = -J[1] * (y1 + c1[1] * s1 + c2[1] * w1)
        t2 = -J[2] * (y2 + c1[2] * s2 + c2[2] * w2)
        sat = False
        tm = self.torque_max
        if tm is not None:
            if t0 > tm[0]: t0, sat = tm[0], True
            elif t0 < -tm[0]: t0, sat = -tm[0], True
            if t1 > tm[1]: t1, sat = tm[1], True
            elif t1 < -tm[1]: t1, sat = -tm[1], True
            if t2 > tm[2]: t2, sat = tm[2], True
            elif t2 < -tm[2]: t2, sat = -tm[2], True
        s = (s0, s1, s2)
        if phi is not None and adapt and not (sat and self.freeze_when_saturated):
            wts = self.rbf.update(wts, phi, s, dt)
        new_state = _new(AttitudeLawState, (wts, (fr, fr_d, fp, fp_d, fy, fy_d), True))
        return (t0, t1, t2), new_state, _new(LawDiag, (s, nn, sat))
