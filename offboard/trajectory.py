"""Reference trajectories in the paper frame (ENU, metres), with analytic derivatives.

``make_trajectory(cfg)`` returns ``sample(t) -> RefSample`` (position, velocity, acceleration,
yaw, yaw rate). ``paper`` is the helix of Section 3:
    p_d = [0.5 sin(0.5 t), 2 cos(0.5 t), 2 + t],   psi_d = 0.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Callable

import numpy as np

from .control.types import RefSample

Sampler = Callable[[float], RefSample]
_new = tuple.__new__   # NamedTuple construction without the Python-level __new__ (hot path)


def _helix(sin, cos, yaw, t):
    """The helix's RefSample at t: floats with ``math``, columns with numpy's ufuncs."""
    s, c = sin(0.5 * t), cos(0.5 * t)
    return _new(RefSample, ((0.5 * s, 2.0 * c, 2.0 + t), (0.25 * c, -s, 1.0),
                            (-0.125 * s, -0.5 * c, 0.0), yaw, 0.0))


def paper_helix(yaw: float = 0.0) -> Sampler:
    # the sampler is the partial itself: one Python frame per sample (the simulators sample
    # it every control step)
    sample = partial(_helix, math.sin, math.cos, yaw)
    sample.table = lambda t: _columns(_helix(np.sin, np.cos, yaw, t)[:3], yaw, 0.0)
    return sample


def hover(position, yaw: float = 0.0) -> Sampler:
    ref = RefSample(tuple(position), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, 0.0)
    return lambda t: ref


def step(start, end, step_time: float, yaw: float = 0.0) -> Sampler:
    a = RefSample(tuple(start), (0.0,) * 3, (0.0,) * 3, yaw, 0.0)
    b = RefSample(tuple(end), (0.0,) * 3, (0.0,) * 3, yaw, 0.0)
    return lambda t: a if t < step_time else b


def figure8(centre, amplitude, period: float, yaw: float = 0.0) -> Sampler:
    """Lemniscate of Gerono: x = c_x + A_x sin(w t), y = c_y + A_y sin(2 w t), w = 2 pi / period."""
    cx, cy, cz = centre
    ax, ay = amplitude
    w = 2.0 * math.pi / period

    def terms(t, sin, cos):
        s1, c1 = sin(w * t), cos(w * t)
        s2, c2 = sin(2 * w * t), cos(2 * w * t)
        return ((cx + ax * s1, cy + ay * s2, cz), (ax * w * c1, 2 * ay * w * c2, 0.0),
                (-ax * w * w * s1, -4 * ay * w * w * s2, 0.0))

    def sample(t: float) -> RefSample:
        p, v, a = terms(t, math.sin, math.cos)
        return RefSample(p, v, a, yaw, 0.0)
    sample.table = lambda t: _columns(terms(t, np.sin, np.cos), yaw, 0.0)
    return sample


def _columns(pva, yaw, yaw_rate) -> np.ndarray:
    p, v, a = pva
    return np.column_stack(np.broadcast_arrays(*p, *v, *a, yaw, yaw_rate)).astype(float, copy=False)


def sample_table(sampler: Sampler, t) -> np.ndarray:
    """The samples at the times ``t`` as rows (pos 3, vel 3, acc 3, yaw, yaw rate): (N, 11).

    Vectorised for the samplers that carry a ``table`` (the same expressions on numpy's
    sin/cos, which agree with the C library's here; tests/test_trajectory.py checks the
    rows against the scalar samples), else one call per time."""
    t = np.asarray(t, dtype=float)
    table = getattr(sampler, "table", None)
    if table is not None:
        return table(t)
    rows = [(*r[0], *r[1], *r[2], r[3], r[4]) for r in map(sampler, t.tolist())]
    return np.array(rows, dtype=float).reshape(len(rows), 11)


def waypoints(points, segment_time: float, yaw: float = 0.0) -> Sampler:
    """Minimum-jerk (quintic) segments through the points, at rest at each one; holds the last."""
    pts = [tuple(p) for p in points]
    T = segment_time
    n = len(pts) - 1

    def sample(t: float) -> RefSample:
        if t <= 0.0:
            return RefSample(pts[0], (0.0,) * 3, (0.0,) * 3, yaw, 0.0)
        i = int(t // T)
        if i >= n:
            return RefSample(pts[-1], (0.0,) * 3, (0.0,) * 3, yaw, 0.0)
        tau = (t - i * T) / T
        sg = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        sd = 30.0 * tau * tau * (1.0 - tau) ** 2 / T
        sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
        a, b = pts[i], pts[i + 1]
        d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
        return RefSample((a[0] + d[0] * sg, a[1] + d[1] * sg, a[2] + d[2] * sg),
                         (d[0] * sd, d[1] * sd, d[2] * sd), (d[0] * sdd, d[1] * sdd, d[2] * sdd),
                         yaw, 0.0)
    return sample


def make_trajectory(cfg) -> Sampler:
    """The sampler named by a :class:`offboard.config.TrajectoryConfig`."""
    yaw = cfg.yaw_rad
    if cfg.name == "paper":
        return paper_helix(yaw)
    if cfg.name == "hover":
        return hover(cfg.hover.position_m, yaw)
    if cfg.name == "step":
        return step(cfg.step.start_m, cfg.step.end_m, cfg.step.step_time_s, yaw)
    if cfg.name == "figure8":
        return figure8(cfg.figure8.centre_m, cfg.figure8.amplitude_m, cfg.figure8.period_s, yaw)
    if cfg.name == "waypoints":
        return waypoints(cfg.waypoints.points_m, cfg.waypoints.segment_time_s, yaw)
    raise ValueError(f"unknown trajectory {cfg.name!r}")


def offset(sampler: Sampler, origin_enu_m, t0: float = 0.0) -> Sampler:
    """The same trajectory translated by ``origin`` and started at time ``t0``."""
    ox, oy, oz = origin_enu_m

    def sample(t: float) -> RefSample:
        r = sampler(t - t0)
        p = r.pos_enu_m
        return RefSample((p[0] + ox, p[1] + oy, p[2] + oz), r.vel_enu_m_s, r.acc_enu_m_s2,
                         r.yaw_rad, r.yaw_rate_rad_s)
    return sample
