"""What the SITL reports, from the truth: the wire-frame telemetry sample, optionally with a
seeded sensor-noise and latency model (``sitl.noise``; off by default, on in
configs/sitl-noisy.yaml), and an estimator's slow drifts (EKF2's, in configs/px4-sih.yaml:
a smooth position drift, the velocity error tied to it; :class:`GaussMarkov`). The physics
never sees the noise: it only changes what is reported.

A sample holds NED/FRD quantities: position, velocity, attitude quaternion and its ZYX Euler
angles, body rates, and specific force (what an accelerometer reads).
"""

from __future__ import annotations

import math
import random
from collections import deque
from typing import NamedTuple

from . import wire


class Sample(NamedTuple):
    pos_ned: tuple
    vel_ned: tuple
    q_ned_frd: tuple
    euler_ned: tuple
    rates_frd: tuple
    acc_frd: tuple


def truth_sample(vehicle) -> Sample:
    x = vehicle.x
    q_enu_flu = wire.q_enu_flu_from_euler(x[6], x[7], x[8])
    # wire.q_ned_frd_from_euler_enu(x[6], x[7], x[8]), from the quaternion just computed
    q = wire.qcanon(wire.qmul(wire.qmul(wire.Q_NED_ENU, q_enu_flu), wire.Q_FLU_FRD))
    w_flu = wire.body_rates_flu_from_euler_rates((x[6], x[7], x[8]), (x[9], x[10], x[11]))
    a = vehicle.acc_enu
    g = vehicle.P.gravity_m_s2
    f_flu = wire.qrot(wire.qconj(q_enu_flu), (a[0], a[1], a[2] + g))
    return Sample((x[1], x[0], -x[2]), (x[4], x[3], -x[5]), q, wire.ned_euler_from_q_ned_frd(q),
                  wire.frd_from_flu(w_flu), wire.frd_from_flu(f_flu))


class TelemetryModel:
    """Truth -> reported sample. ``record`` is called after every plant step, ``sample`` when a
    message is built (once per step). The sample at step k depends on the seed, k and the
    truth only, not on which steps before it built one."""

    def __init__(self, cfg, dt_s: float):
        self.cfg = cfg
        self.enabled = bool(cfg.enabled)
        self.delay_steps = int(round(cfg.delay_s / dt_s)) if self.enabled else 0
        self._hist: deque = deque(maxlen=self.delay_steps + 1)
        self._vehicle = None
        # the white noise of the sample at step k is drawn from a stream seeded by (seed, k):
        # which steps build a sample depends on when a client asked for which stream, and one
        # shared stream would give every later sample other draws (a lockstep flight would
        # then depend on the host's timing when the client connected)
        self._rng = random.Random(cfg.seed)
        self._seed_base = int(cfg.seed) << 40
        # the estimator's slow drifts and attitude bias (Gauss-Markov per axis), each from its
        # own seeded stream so that switching them on leaves the white noise of a seed as it was
        def drift(std, tau, smooth=None):
            if self.enabled and any(std):
                return GaussMarkov(std, tau, dt_s, cfg.seed, smooth)
            return None
        self._drifts = [drift(cfg.pos_drift_std_m, cfg.pos_drift_tau_s, cfg.pos_drift_smooth_s),
                        drift(cfg.vel_drift_std_m_s, cfg.vel_drift_tau_s)]
        self._att_bias = drift(cfg.att_bias_std_rad, cfg.att_bias_tau_s)

    def att_bias_q(self, k: int):
        """The attitude estimate's bias at step k as a body (FRD) quaternion b: reported
        q = q_true b; None without one."""
        ab = self._att_bias
        if ab is None:
            return None
        if self._vehicle.on_ground:
            ab.hold(k)
        r, p, y = ab.at(k)
        q = (1.0, 0.5 * r, 0.5 * p, 0.5 * y)
        n = wire.qnorm(q)
        return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)

    def attach(self, vehicle) -> None:
        """The vehicle whose truth is reported (``record`` is only needed with a delay)."""
        self._vehicle = vehicle

    def record(self, k: int, vehicle) -> None:
        self._vehicle = vehicle
        if self.delay_steps:
            self._hist.append(truth_sample(vehicle))

    def sample(self, k: int) -> Sample:
        if self.delay_steps and self._hist:
            s = self._hist[0]
        else:
            s = truth_sample(self._vehicle)
        if not self.enabled:
            return s
        c = self.cfg
        self._rng.seed(self._seed_base + k)
        g = self._rng.gauss
        pos = tuple(p + g(0.0, sd) for p, sd in zip(s.pos_ned, c.pos_std_m))
        vel = tuple(v + g(0.0, sd) for v, sd in zip(s.vel_ned, c.vel_std_m_s))
        dp, dv = self._drifts
        if (dp is not None or dv is not None) and self._vehicle.on_ground:
            # the drifts grow in flight only (what was measured is airborne; on the ground
            # PX4's estimator is held by its land detector): they start from zero at the
            # first take-off and are held while on the ground
            for p in (dp, dv):
                if p is not None:
                    p.hold(k)
        if dp is not None:
            d = dp.at(k)
            pos = tuple(p + x for p, x in zip(pos, d))
            vel = tuple(v + gk * x for v, gk, x in zip(vel, c.vel_drift_pos_gain_per_s, d))
        if dv is not None:
            vel = tuple(v + d for v, d in zip(vel, dv.at(k)))
        sa = c.att_std_rad
        dq = (1.0, 0.5 * g(0.0, sa), 0.5 * g(0.0, sa), 0.5 * g(0.0, sa))
        q = wire.qcanon(wire.qmul(s.q_ned_frd, dq))
        bq = self.att_bias_q(k)
        if bq is not None:
            q = wire.qcanon(wire.qmul(q, bq))
        rates = tuple(r + g(0.0, c.rate_std_rad_s) for r in s.rates_frd)
        acc = tuple(a + g(0.0, c.acc_std_m_s2) for a in s.acc_frd)
        return Sample(pos, vel, q, wire.ned_euler_from_q_ned_frd(q), rates, acc)


class GaussMarkov:
    """Per-axis Gauss-Markov drift sampled at plant steps: a first-order process (stationary
    std ``std``, correlation time ``tau_s``), optionally smoothed by a first-order lag of time
    constant ``smooth_s`` (a second-order process: an estimator's drift is smooth, with
    millimetres above 0.5 Hz), the input scaled so the output's stationary std is ``std``.
    ``at(k)`` advances it step by step from the last step asked for to step k, so the value
    depends only on the seed and the steps held (not on how the steps are asked for). It
    starts from zero."""

    def __init__(self, std, tau_s, dt_s: float, seed: int, smooth_s=None):
        self.std = tuple(float(x) for x in std)
        tau = tuple(float(t) for t in tau_s)
        sm = tuple(float(t) for t in smooth_s) if smooth_s is not None else (0.0,) * len(tau)
        self.a = tuple(math.exp(-dt_s / t) for t in tau)
        self.b = tuple(math.exp(-dt_s / t) if t > 0.0 else 0.0 for t in sm)
        # OU(tau) -> lag(ts): output variance = input variance x tau / (tau + ts)
        self.s_in = tuple(sd * math.sqrt((t + ts) / t) for sd, t, ts in zip(self.std, tau, sm))
        self.w = tuple(si * math.sqrt(1.0 - a * a) for si, a in zip(self.s_in, self.a))
        # a stream of its own: seeded from the model's seed and the process's parameters
        self._rng = random.Random(f"gauss-markov/{seed}/{self.std}/{tau}/{sm}")
        # what one step of each axis uses: (axis, a, b, 1 - b, w)
        self._axes = tuple(zip(range(len(self.a)), self.a, self.b, (1.0 - b for b in self.b),
                               self.w))
        self.u = [0.0] * len(self.std)
        self.x = (0.0,) * len(self.std)
        self.k = None

    def hold(self, k: int) -> None:
        """Keep the value as it is up to step k (the steps until k do not advance it)."""
        self.k = k

    def at(self, k: int) -> tuple:
        if self.k is None:
            self.k = k
        n = k - self.k
        if n > 0:
            # step by step, every axis in each step: the draws go to the same steps and axes
            # however the steps are asked for (one call per step, or one for many)
            g = self._rng.gauss
            u, x = self.u, list(self.x)
            axes = self._axes
            for _ in range(n):
                for i, a, b, b1, w in axes:
                    u[i] = ui = a * u[i] + w * g(0.0, 1.0)
                    x[i] = b * x[i] + b1 * ui
            self.x = tuple(x)
            self.k = k
        return self.x
