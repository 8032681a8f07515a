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

from .compile import cpython_fields, law
from .position import ANN, VARIANTS, tsmc_core
from .rbf import LawBuffers, RbfNetwork, RbfParams, Weights, rbf_update
from .tsm import switch_constants
from .types import AttitudeMeas, AttitudeThrustCmd, Law, LawDiag

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_new = tuple.__new__   # NamedTuple construction without the Python-level __new__


def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def lowpass_roll_pitch(prev, roll_rad: float, pitch_rad: float, dt: float, cutoff_hz: float):
    """First-order low-pass (cut-off ``cutoff_hz``) of a commanded (roll, pitch): the new
    filtered pair from the previous one ``prev``; ``prev`` None starts at the input."""
    if prev is None:
        return (roll_rad, pitch_rad)
    a = dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))
    r, p = prev
    return (r + a * (roll_rad - r), p + a * (pitch_rad - p))


@law
def clip_symmetric(x: float, limit: float):
    """(x limited to [-limit, limit], whether it was)."""
    if x > limit:
        return limit, True
    if x < -limit:
        return -limit, True
    return x, False


@law
def filter_matrix(omega: float, dt: float):
    """The command filter's exact (ZOH) transition matrix over dt: (m00, m01, m10, m11)."""
    ex = math.exp(-omega * dt)
    return (ex * (1.0 + omega * dt), ex * dt, -ex * omega * omega * dt, ex * (1.0 - omega * dt))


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

    def matrix(self, dt: float):
        """filter_matrix(omega, dt), kept for the last dt."""
        if dt != self._dt:
            self._m = filter_matrix(self.omega, dt)
            self._dt = dt
        return self._m

    def step(self, x: float, xd: float, u: float, rate: float, dt: float):
        """Advance one period with input u (held) and rate feed-forward ``rate``.

        Returns (x, x_dot, x_ddot) at the end of the period.
        """
        m = self.matrix(dt)
        w = self.omega
        return filter_axes(m, w * w, 2.0 * w, dt, x, xd, u, x, xd, u, x, xd, u, rate)[6:]


@law
def filter_axes(m, w2: float, w_2: float, dt: float, x0: float, xd0: float, u0: float,
                x1: float, xd1: float, u1: float, x2: float, xd2: float, u2: float, rate2: float):
    """Three axes of the command filter over dt (m = filter_matrix(omega, dt), w2 = omega^2,
    w_2 = 2 omega), axis i from (x_i, x_dot_i) with input u_i, the last axis (yaw) with the
    rate feed-forward rate2: (x, x_dot, x_ddot) of axis 0, then of axis 1, then of axis 2, at
    the end of the period."""
    m00, m01, m10, m11 = m
    nw2 = -w2                            # once, not a negated float per axis
    a = x0 - u0
    a, b = m00 * a + m01 * xd0, m10 * a + m11 * xd0
    y0, yd0, ydd0 = a + u0, b, nw2 * a - w_2 * b
    a = x1 - u1
    a, b = m00 * a + m01 * xd1, m10 * a + m11 * xd1
    y1, yd1, ydd1 = a + u1, b, nw2 * a - w_2 * b
    a = x2 - u2
    b = xd2 - rate2
    a, b = m00 * a + m01 * b, m10 * a + m11 * b
    return (y0, yd0, ydd0, y1, yd1, ydd1, a + u2 + rate2 * dt, b + rate2, nw2 * a - w_2 * b)


@law
def filter_start(rd: float, pd: float, yd: float):
    """The command filter's state (x, x_dot for roll, pitch, yaw) on its first command: at the
    command, at rest (AttitudeLawState.filt before the law is primed)."""
    return rd, 0.0, pd, 0.0, yd, 0.0


class AttitudeLawState(NamedTuple):
    weights: Weights
    # command filter (x, x_dot) for roll, pitch, yaw; yaw x is unwrapped (continuous)
    filt: tuple[float, float, float, float, float, float]
    primed: bool    # the filter was initialised on the first reference


class AttitudeGains(NamedTuple):
    """Everything :func:`attitude_tsmc` reads (from the configuration, in AttitudeTsmc)."""
    variant: int                 # ANN, MB, LINEAR or NTSM
    J: tuple                     # inertia the law believes
    k_ang: tuple                 # angular drag the law believes (mb)
    alpha: tuple
    beta: tuple
    c1: tuple
    c2: tuple
    e_min: float
    lam: tuple
    ntsm_beta: tuple
    ntsm_pq: float
    accel_ff: bool               # the model-based variants feed xi_d_ddot forward (eq. 17)
    switch_kind: int
    inv_eps: float
    errors_input: bool
    freeze_when_saturated: bool
    w2: float                    # command filter omega^2
    w_2: float                   # and 2 omega
    torque_max: tuple            # inf: no limit
    torque_limited: bool         # some torque_max is finite
    rbf: RbfParams


@law
def attitude_tsmc(gn, w0, w1, w2, z, phi, fm, ph: float, th: float, ps: float, p: float,
                  q: float, r: float, rd: float, pd: float, yd: float, yaw_rate: float,
                  f0: float, f1: float, f2: float, f3: float, f4: float, f5: float,
                  dt: float, adapt: bool):
    """One period of the attitude law (module doc; gains ``gn``: AttitudeGains), the command
    filter (state f0..f5, matrix fm = filter_matrix(omega, dt)) included. Weight columns
    w0..w2 are adapted in place; ``z`` and ``phi`` are work buffers. Returns (tau0, tau1, tau2,
    s0, s1, s2, nn0, nn1, nn2, saturated, weights_changed, f0..f5)."""
    # command filter, three axes; yaw unwrapped next to the filter's continuous yaw, with the
    # yaw-rate feed-forward
    yd_u = f4 + ((yd - f4 + _PI) % _TWO_PI - _PI)
    fr, fr_d, fr_dd, fp, fp_d, fp_dd, fy, fy_d, fy_dd = filter_axes(
        fm, gn.w2, gn.w_2, dt, f0, f1, rd, f2, f3, pd, f4, f5, yd_u, yaw_rate)
    e0 = ph - rd                                                            # eq. 15
    e1 = th - pd
    e2 = (ps - yd + _PI) % _TWO_PI - _PI                                    # wrap_pi
    d0, d1, d2 = p - fr_d, q - fp_d, r - fy_d
    J = gn.J
    m0 = m1 = m2 = 0.0                   # the ann variant has no model term
    if gn.variant != ANN:                # model term of eq. 17: f_xi(xi, xi_dot) - xi_d_ddot
        k = gn.k_ang
        ar, ap, ay = (fr_dd, fp_dd, fy_dd) if gn.accel_ff else (0.0, 0.0, 0.0)
        m0 = (q * r * (J[1] - J[2]) - k[0] * p * abs(p)) / J[0] - ar
        m1 = (p * r * (J[2] - J[0]) - k[1] * q * abs(q)) / J[1] - ap
        m2 = (p * q * (J[0] - J[1]) - k[2] * r * abs(r)) / J[2] - ay
    s0, s1, s2, q0, q1, q2, n0, n1, n2, anyp = tsmc_core(
        gn, w0, w1, w2, z, phi, e0, e1, e2, d0, d1, d2, ph, th, ps, p, q, r, rd, pd, yd, fr_d,
        fp_d, fy_d, fr_dd, fp_dd, fy_dd, m0, m1, m2)
    t0, t1, t2 = -J[0] * q0, -J[1] * q1, -J[2] * q2
    sat = False
    if gn.torque_limited:
        tm = gn.torque_max
        t0, sat0 = clip_symmetric(t0, tm[0])
        t1, sat1 = clip_symmetric(t1, tm[1])
        t2, sat2 = clip_symmetric(t2, tm[2])
        sat = sat0 or sat1 or sat2
    changed = False                      # the adaptive law (eq. 20), unless frozen
    if adapt and gn.variant == ANN and not (sat and gn.freeze_when_saturated):
        changed = rbf_update(gn.rbf, w0, w1, w2, phi, anyp, s0, s1, s2, dt)
    return (t0, t1, t2, s0, s1, s2, n0, n1, n2, sat, changed, fr, fr_d, fp, fp_d, fy, fy_d)


def _expanded_law():
    from .inline import cpython
    return cpython(attitude_tsmc)


class AttitudeTsmc(Law):
    """The attitude sliding-mode law; ``variant`` is 'ann' (the paper), 'mb', 'linear' or
    'ntsm' (``ntsm`` = (beta per axis, p/q)); ``accel_feedforward`` off drops xi_d_ddot from
    the model-based variants' model term (docs/findings.md).

    ``airframe`` supplies the inertia J (and drag, for 'mb') the law believes.
    """

    def __init__(self, cfg, airframe, variant: str = "ann", linear_lambda=(2.0, 2.0, 2.0),
                 ntsm=((1.7, 1.7, 1.7), 5.0 / 3.0), accel_feedforward: bool = True):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}")
        self.variant = variant
        self.J = tuple(airframe.inertia_kg_m2)
        r = cfg.rbf
        self.rbf = RbfNetwork.from_config(r, literal_sign=cfg.literal_signs)
        self.buffers = LawBuffers(self.rbf.n_inputs, self.rbf.nodes)
        self.filter = CommandFilter(cfg.command_filter_rad_s)
        w = self.filter.omega
        tm = tuple(cfg.torque_max_nm) if cfg.torque_max_nm is not None else (math.inf,) * 3
        self.gains = AttitudeGains(
            VARIANTS.index(variant), self.J, tuple(airframe.drag_ang_n_s_rad), tuple(cfg.alpha),
            tuple(cfg.beta), tuple(cfg.c1), tuple(cfg.c2), cfg.e_min, tuple(linear_lambda),
            tuple(float(b) for b in ntsm[0]), float(ntsm[1]), bool(accel_feedforward),
            *switch_constants(cfg.switching, cfg.eps),
            r.input == "errors", r.freeze_when_saturated, w * w, 2.0 * w, tm,
            any(t < math.inf for t in tm), self.rbf.params)
        self.gains_slots = cpython_fields(self.gains)   # as step() and sim.py pass them (slot reads)
        # the law with the laws it calls expanded (inline.py), as the modules hold them now:
        # this wrapper steps the SITL's Python vehicle (the daemon has no attitude law, and
        # does not import inline.py)
        self._law = _expanded_law()

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_law"}   # generated code

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._law = _expanded_law()

    def initial_state(self) -> AttitudeLawState:
        return AttitudeLawState(self.rbf.zero_weights(), (0.0,) * 6, False)

    def step(self, state: AttitudeLawState, meas: AttitudeMeas, cmd: AttitudeThrustCmd,
             dt: float, adapt: bool = True):
        (ph, th, ps), (p, q, r) = meas
        rd, pd, yd, _, yaw_rate = cmd
        f0, f1, f2, f3, f4, f5 = state[1] if state[2] else filter_start(rd, pd, yd)
        flt = self.filter
        fm = flt._m if dt == flt._dt else flt.matrix(dt)   # matrix(dt), its cache read inline
        b = self.buffers
        w = state[0]
        if w is not b.holds:         # copy-on-write (rbf.LawBuffers)
            b.load(w)
        b.holds = None
        (t0, t1, t2, s0, s1, s2, n0, n1, n2, sat, changed, g0, g1, g2, g3, g4, g5) = self._law(
            self.gains_slots, b.w0, b.w1, b.w2, b.z, b.phi, fm, ph, th, ps, p, q, r, rd, pd, yd,
            yaw_rate, f0, f1, f2, f3, f4, f5, dt, adapt)
        if changed:
            w = (tuple(b.w0), tuple(b.w1), tuple(b.w2))
        b.holds = w
        new_state = _new(AttitudeLawState, (w, (g0, g1, g2, g3, g4, g5), True))
        return (t0, t1, t2), new_state, _new(LawDiag, ((s0, s1, s2), (n0, n1, n2), sat))
