"""The take-off reference: a quintic per axis from rest at the take-off point to the
trajectory's start, arriving with the trajectory's velocity and acceleration, so tracking
begins without a step. Yaw blends (shortest way) from the vehicle's heading to the
trajectory's. Paper frame (ENU), metres, seconds.
"""

from __future__ import annotations

import math

from .control.types import RefSample


def _quintic(p0, v0, a0, p1, v1, a1, T):
    # p(t) = c0 + c1 t + ... + c5 t^5 with the six boundary conditions
    c0, c1, c2 = p0, v0, a0 / 2.0
    d = p1 - (c0 + c1 * T + c2 * T * T)
    dv = v1 - (c1 + 2 * c2 * T)
    da = a1 - 2 * c2
    T3, T4, T5 = T ** 3, T ** 4, T ** 5
    c3 = (10 * d - 4 * dv * T + 0.5 * da * T * T) / T3
    c4 = (-15 * d + 7 * dv * T - da * T * T) / T4
    c5 = (6 * d - 3 * dv * T + 0.5 * da * T * T) / T5
    return (c0, c1, c2, c3, c4, c5)


def takeoff_reference(origin_enu_m, yaw0_rad: float, target: RefSample, duration_s: float):
    """sample(t) for t in [0, duration_s] (held at the ends outside)."""
    start = RefSample(tuple(origin_enu_m), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw0_rad, 0.0)
    return transition_reference(start, target, duration_s)


def descent_duration_s(height_m: float, speed_max_m_s: float) -> float:
    """Duration of a quintic rest-to-rest move of ``height_m`` whose peak speed is
    ``speed_max_m_s`` (the quintic's peak is 1.875 x its mean speed)."""
    return max(1.0, 1.875 * abs(height_m) / speed_max_m_s)


def transition_reference(start: RefSample, target: RefSample, duration_s: float):
    """Quintic per axis from ``start`` (position, velocity, acceleration) to ``target``;
    sample(t) for t in [0, duration_s] (held at the ends outside)."""
    T = float(duration_s)
    if not T > 0.0:
        raise ValueError("transition duration must be > 0")
    yaw0_rad = start.yaw_rad
    coeffs = [_quintic(start.pos_enu_m[i], start.vel_enu_m_s[i], start.acc_enu_m_s2[i],
                       target.pos_enu_m[i], target.vel_enu_m_s[i], target.acc_enu_m_s2[i], T)
              for i in range(3)]
    dyaw = math.atan2(math.sin(target.yaw_rad - yaw0_rad), math.cos(target.yaw_rad - yaw0_rad))

    def sample(t: float) -> RefSample:
        t = min(max(t, 0.0), T)
        pos, vel, acc = [], [], []
        for c in coeffs:
            pos.append(c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5])))))
            vel.append(c[1] + t * (2 * c[2] + t * (3 * c[3] + t * (4 * c[4] + t * 5 * c[5]))))
            acc.append(2 * c[2] + t * (6 * c[3] + t * (12 * c[4] + t * 20 * c[5])))
        tau = t / T
        sg = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        sd = 30.0 * tau * tau * (1.0 - tau) ** 2 / T
        yaw = yaw0_rad + dyaw * sg
        yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        return RefSample(tuple(pos), tuple(vel), tuple(acc), yaw, dyaw * sd)
    return sample
