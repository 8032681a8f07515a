"""What the SITL reports, from the truth: the wire-frame telemetry sample, optionally with a
seeded sensor-noise and latency model (``sitl.noise``; off by default, on in
configs/sitl-noisy.yaml). The physics never sees the noise: it only changes what is reported.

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
    message is built. Deterministic for a given seed and step sequence."""

    def __init__(self, cfg, dt_s: float):
        self.cfg = cfg
        self.enabled = bool(cfg.enabled)
        self.delay_steps = int(round(cfg.delay_s / dt_s)) if self.enabled else 0
        self._hist: deque = deque(maxlen=self.delay_steps + 1)
        self._vehicle = None
        self._rng = random.Random(cfg.seed)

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
        g = self._rng.gauss
        pos = tuple(p + g(0.0, sd) for p, sd in zip(s.pos_ned, c.pos_std_m))
        vel = tuple(v + g(0.0, sd) for v, sd in zip(s.vel_ned, c.vel_std_m_s))
        sa = c.att_std_rad
        dq = (1.0, 0.5 * g(0.0, sa), 0.5 * g(0.0, sa), 0.5 * g(0.0, sa))
        q = wire.qcanon(wire.qmul(s.q_ned_frd, dq))
        rates = tuple(r + g(0.0, c.rate_std_rad_s) for r in s.rates_frd)
        acc = tuple(a + g(0.0, c.acc_std_m_s2) for a in s.acc_frd)
        return Sample(pos, vel, q, wire.ned_euler_from_q_ned_frd(q), rates, acc)
