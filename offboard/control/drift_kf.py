"""A Kalman filter of an autopilot's estimator drift for the position loop (issue 14).

PX4's EKF2 reports to an offboard link a position that drifts from the truth and a velocity
whose error is tied to that drift (scripts/px4_estimator_fit.py, on a genuine PX4 SIH against
its ground truth; docs/px4-sih-model.md):

    z_p = p + d + n_p,            z_v = v + g d + e + n_v

with d a smoothed Gauss-Markov drift (u' = -u / tau + w_u, d' = (u - d) / ts), e the
velocity's own Gauss-Markov drift, g the velocity error per metre of position drift, n white.
The vehicle moves by the model the predictor uses (offboard/control/predict.py),

    p' = v,   v' = a + b - (k/m) v + w_a,   b' = w_b

with ``a`` the commands' model acceleration acting now (:func:`predict.active_accel`) and
``b`` the unmodelled acceleration (mass, drag, wind) as a random walk. Per axis the filter
estimates x = [p, v, u, d, e, b]. The law must make the *reported* position follow the
reference, so the position loop gets the reported position, the filter's estimate of its
derivative v + d' (consistent with it, whatever the reported velocity's error) and b.

The gain is the steady-state Kalman gain of the model discretised (Euler) at the nominal
sample period, computed once with numpy (:func:`design`); :func:`step` is pure Python: one
prediction over the actual dt and one update. A non-finite measurement is not fused (the
prediction is kept) and counted in the state. Pure: state, measurement, dt in; new state out.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from .predict import observe_position

N_STATES = 6            # p, v, u, d, e, b
P, V, U, D, E, B = range(N_STATES)


class AxisModel(NamedTuple):
    """One axis of the estimator model and the filter's process noise (SI units)."""
    pos_std_m: float            # white on the reported position
    vel_std_m_s: float          # white on the reported velocity
    drift_std_m: float          # d's stationary std
    drift_tau_s: float          # u's correlation time
    drift_smooth_s: float       # d's lag behind u (> 0)
    vel_drift_gain_per_s: float  # g
    vel_drift_std_m_s: float    # e's stationary std
    vel_drift_tau_s: float      # e's correlation time
    accel_psd_m2_s3: float      # white acceleration the model misses, intensity
    bias_psd_m2_s5: float       # b's random walk, intensity
    k_over_m_per_s: float       # the drag the model believes


class AxisGain(NamedTuple):
    model: AxisModel
    gain: tuple                 # N_STATES x 2 (position, velocity innovation)


class KfState(NamedTuple):
    x: tuple                    # per axis, a tuple of N_STATES
    refused: int                # measurements not fused (non-finite)


def _matrices(m: AxisModel):
    """Continuous A (N x N), Q diagonal intensities (N), H (2 x N), R diagonal (2); the
    commands' acceleration enters v' with gain 1 (:func:`step`)."""
    A = [[0.0] * N_STATES for _ in range(N_STATES)]
    A[P][V] = 1.0
    A[V][V] = -m.k_over_m_per_s
    A[V][B] = 1.0
    A[U][U] = -1.0 / m.drift_tau_s
    A[D][U] = 1.0 / m.drift_smooth_s
    A[D][D] = -1.0 / m.drift_smooth_s
    A[E][E] = -1.0 / m.vel_drift_tau_s
    # u's input scaled so that d's stationary std is drift_std (as the SITL's GaussMarkov)
    s_in2 = m.drift_std_m ** 2 * (m.drift_tau_s + m.drift_smooth_s) / m.drift_tau_s
    Q = [0.0] * N_STATES
    Q[V] = m.accel_psd_m2_s3
    Q[U] = 2.0 * s_in2 / m.drift_tau_s
    Q[E] = 2.0 * m.vel_drift_std_m_s ** 2 / m.vel_drift_tau_s
    Q[B] = m.bias_psd_m2_s5
    H = [[0.0] * N_STATES for _ in range(2)]
    H[0][P] = H[0][D] = 1.0
    H[1][V] = 1.0
    H[1][D] = m.vel_drift_gain_per_s
    H[1][E] = 1.0
    R = [m.pos_std_m ** 2, m.vel_std_m_s ** 2]
    return A, Q, H, R


def design(models: Sequence[AxisModel], dt_s: float, iterations: int = 20000) -> tuple:
    """The steady-state gain per axis for samples every ``dt_s`` (numpy; once, at setup)."""
    import numpy as np

    out = []
    for m in models:
        A, Q, H, R = _matrices(m)
        F = np.eye(N_STATES) + dt_s * np.array(A)
        Qd = np.diag(Q) * dt_s
        Hm, Rm = np.array(H), np.diag(R)
        Pm = np.diag([1.0, 1.0, m.drift_std_m ** 2, m.drift_std_m ** 2,
                      m.vel_drift_std_m_s ** 2 + 1e-6, 1.0])
        K = None
        for _ in range(iterations):
            Pp = F @ Pm @ F.T + Qd
            S = Hm @ Pp @ Hm.T + Rm
            Kn = Pp @ Hm.T @ np.linalg.inv(S)
            Pm = (np.eye(N_STATES) - Kn @ Hm) @ Pp
            Pm = 0.5 * (Pm + Pm.T)
            if K is not None and np.max(np.abs(Kn - K)) < 1e-12:
                K = Kn
                break
            K = Kn
        out.append(AxisGain(m, tuple(tuple(float(k) for k in row) for row in K)))
    return tuple(out)


def axis_models(em, k_over_m: Sequence[float], vel_gain_scale: float = 1.0) -> tuple:
    """The three axes' models (the daemon's ENU x, y, z) from a ``daemon.estimator_model``
    config section and the drag the law believes; ``vel_gain_scale`` scales g (0: a filter
    without the velocity's drift structure, for comparison)."""
    dr, vd = em.drift, em.vel_drift
    return tuple(AxisModel(em.pos_std_m[i], em.vel_std_m_s[i], dr.std_m[i], dr.tau_s[i],
                           dr.smooth_s[i], vel_gain_scale * em.vel_drift_gain_per_s[i],
                           vd.std_m_s[i], vd.tau_s[i], em.accel_psd_m2_s3[i],
                           em.bias_psd_m2_s5[i], float(k_over_m[i])) for i in range(3))


def daemon_gains(em, k_over_m: Sequence[float], rate_hz: float):
    """The gains for ``daemon.estimator_model`` at the position loop's rate; None when off."""
    return design(axis_models(em, k_over_m), 1.0 / rate_hz) if em.enabled else None


def _finite(pos, vel) -> bool:
    """Whether a reported sample can be fused (every value finite)."""
    return all(math.isfinite(z) for z in pos) and all(math.isfinite(z) for z in vel)


def track(state: KfState | None, pos, vel, accel, dt: float, gains, airborne: bool) -> KfState:
    """The daemon's use: on the ground (or at the first sample) the filter starts again from
    the reported sample; in flight one :func:`step`."""
    if state is None or not airborne:
        refused = state.refused if state is not None else 0
        if not _finite(pos, vel):
            base = state if state is not None else initial_state((0.0,) * 3, (0.0,) * 3)
            return base._replace(refused=refused + 1)
        return initial_state(pos, vel)._replace(refused=refused)
    return step(state, pos, vel, accel, dt, gains)


def position_inputs(kf, gains, pobs, pobs_w: float, pos, vel, accel, k_over_m, dt: float,
                    airborne: bool, b_gain=(1.0, 1.0, 1.0), blend: float = 0.0):
    """What the position loop and the predictor get from the reported sample: (velocity,
    unmodelled acceleration, new filter state, new observer state). With the filter alone
    (``gains``): its velocity v + d' and b. With the position observer alone (``pobs_w`` > 0,
    :func:`predict.observe_position`): its velocity and constant-acceleration state. With
    both: the observer, fed the commands' model acceleration plus the filter's b, gives the
    velocity, and the observer's remaining mismatch plus ``b_gain`` (per axis) times the
    filter's b is the unmodelled acceleration the predictor adds (the filter tells drift from
    mismatch; the observer keeps the loop's velocity at its bandwidth); ``blend`` of the
    velocity is the filter's own, the rest the observer's."""
    b_kf = (0.0, 0.0, 0.0)
    if gains is not None:
        kf = track(kf, pos, vel, accel, dt, gains, airborne)
        _, vel_kf, b_kf, _ = outputs(kf, gains)
        if pobs_w <= 0.0:
            return vel_kf, b_kf, kf, pobs
    if pobs is None or not airborne:
        pobs = (tuple(pos), tuple(vel), (0.0, 0.0, 0.0))
    else:
        if gains is not None:
            accel = tuple(a + b for a, b in zip(accel, b_kf))
        pobs = observe_position(pobs, pos, accel, k_over_m, dt, pobs_w)
    _, v_obs, b_obs = pobs
    if gains is None:                # the observer alone: nothing of the filter's to add
        return v_obs, b_obs, kf, pobs
    if blend > 0.0:
        v_obs = tuple(a + blend * (b - a) for a, b in zip(v_obs, vel_kf))
    return v_obs, tuple(a + g * b for a, b, g in zip(b_obs, b_kf, b_gain)), kf, pobs


def initial_state(pos: Sequence[float], vel: Sequence[float]) -> KfState:
    """At rest on the ground: no drift, no bias; the reported sample taken as the truth."""
    return KfState(tuple((float(p), float(v), 0.0, 0.0, 0.0, 0.0) for p, v in zip(pos, vel)), 0)


def step(state: KfState, pos: Sequence[float], vel: Sequence[float], accel: Sequence[float],
         dt: float, gains: Sequence[AxisGain]) -> KfState:
    """One prediction over ``dt`` (Euler, the model acceleration ``accel`` acting) and one
    update with the reported ``pos`` and ``vel``; a sample with a non-finite value is not
    fused (counted in ``refused``)."""
    fuse = _finite(pos, vel)
    xs = []
    for i, ag in enumerate(gains):
        m = ag.model
        p, v, u, d, e, b = state.x[i]
        ts = m.drift_smooth_s
        # prediction
        pn = p + dt * v
        vn = v + dt * (accel[i] + b - m.k_over_m_per_s * v)
        un = u - dt * u / m.drift_tau_s
        dn = d + dt * (u - d) / ts
        en = e - dt * e / m.vel_drift_tau_s
        if fuse:
            rp = pos[i] - (pn + dn)
            rv = vel[i] - (vn + m.vel_drift_gain_per_s * dn + en)
            k = ag.gain
            pn += k[P][0] * rp + k[P][1] * rv
            vn += k[V][0] * rp + k[V][1] * rv
            un += k[U][0] * rp + k[U][1] * rv
            dn += k[D][0] * rp + k[D][1] * rv
            en += k[E][0] * rp + k[E][1] * rv
            b += k[B][0] * rp + k[B][1] * rv
        xs.append((pn, vn, un, dn, en, b))
    return KfState(tuple(xs), state.refused + (0 if fuse else 1))


def outputs(state: KfState, gains: Sequence[AxisGain]):
    """(reported position's estimate p + d, its derivative v + d', unmodelled acceleration b,
    drift d) per axis."""
    pos, vel, bias, drift = [], [], [], []
    for x, ag in zip(state.x, gains):
        p, v, u, d, e, b = x
        pos.append(p + d)
        vel.append(v + (u - d) / ag.model.drift_smooth_s)
        bias.append(b)
        drift.append(d)
    return tuple(pos), tuple(vel), tuple(bias), tuple(drift)
