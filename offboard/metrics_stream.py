"""The tracking metrics of :func:`offboard.metrics.tracking_metrics`, accumulated chunk by
chunk, for records too long to hold in memory (an hour of flight is 360 000 samples at
100 Hz): the daemon's streamed trace.csv and the SITL's truth.npz.

Same definitions, same keys; the sums are accumulated per chunk, so a figure can differ
from the in-memory one in the last bits of its float rounding (tests/test_soak_memory.py
compares them with rtol 1e-12), never in what it measures.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .metrics import METRIC_KEYS, _f, _list


def _mx(a: float, b: float) -> float:
    """max() that propagates NaN, as numpy's max does."""
    return math.nan if (math.isnan(a) or math.isnan(b)) else max(a, b)


class TrackingAccumulator:
    """``add(t, pos, pos_ref, ...)`` once per chunk (rows in time order), then ``result()``.

    ``att``/``att_ref`` are sampled at ``t`` (as the daemon's trace), the thrust channel too
    (``ctrl``); ``nn_pos`` is the position network's output norm."""

    def __init__(self, window_start_s: float = 2.0, *, att: bool = False, ctrl: bool = False,
                 tilt: bool = False, nn: bool = False):
        self.ws = window_start_s
        self.has_att, self.has_ctrl, self.has_tilt, self.has_nn = att, ctrl, tilt, nn
        self.n = 0
        self.t_first: Optional[float] = None
        self.t_last: Optional[float] = None
        self.n_win = 0
        self.sq3 = 0.0
        self.sq_xyz = np.zeros(3)
        self.err_max = -math.inf
        self.diverged = False
        # settle times: the index after the last sample outside the band, per band
        self.bands = (0.05, 0.10)
        self.any_out = [False, False]
        self.after_t: list[Optional[float]] = [None, None]
        self.pending = [False, False]
        self.att_sq = np.zeros(2)
        self.tilt_max = -math.inf
        self.n_tilt = 0
        self.thr_tv = 0.0
        self.thr_prev: Optional[float] = None
        self.ctrl_t0: Optional[float] = None
        self.ctrl_t1: Optional[float] = None
        self.n_ctrl = 0
        self.nn_max = -math.inf
        self.n_nn = 0

    def add(self, t, pos, pos_ref, *, att=None, att_ref=None, tilt=None, thrust=None,
            nn_pos=None) -> None:
        t = np.asarray(t, dtype=float)
        k = len(t)
        if k == 0:
            return
        if self.t_first is None:
            self.t_first = float(t[0])
        self.t_last = float(t[-1])
        self.n += k
        err = np.asarray(pos, dtype=float) - np.asarray(pos_ref, dtype=float)
        err3 = np.sqrt(np.sum(err * err, axis=1))
        win = t >= self.ws
        if np.any(win):
            ew = err[win]
            self.n_win += int(win.sum())
            self.sq3 += float(np.sum(np.sum(ew * ew, axis=1)))
            self.sq_xyz += np.sum(ew * ew, axis=0)
            self.err_max = _mx(self.err_max, float(np.max(err3[win])))
        for b, band in enumerate(self.bands):
            outside = np.flatnonzero(~(err3 <= band))
            if self.pending[b]:               # the sample after last chunk's last one
                self.after_t[b] = float(t[0])
                self.pending[b] = False
            if outside.size:
                self.any_out[b] = True
                last = int(outside[-1])
                if last >= k - 1:
                    self.after_t[b] = None
                    self.pending[b] = True
                else:
                    self.after_t[b] = float(t[last + 1])
        if not np.all(np.isfinite(err3)) or np.any(err3 > 10.0):
            self.diverged = True
        if self.has_att and np.any(win):
            ea = np.asarray(att)[win, :2] - np.asarray(att_ref)[win, :2]
            self.att_sq += np.sum(ea * ea, axis=0)
        if self.has_tilt and tilt is not None and len(tilt):
            tilt = np.asarray(tilt, dtype=float)
            self.tilt_max = _mx(self.tilt_max, float(np.max(tilt)))
            self.n_tilt += len(tilt)
            if np.any(tilt > math.pi / 2):
                self.diverged = True
        if self.has_ctrl and thrust is not None and np.any(win):
            th = np.asarray(thrust, dtype=float)[win]
            tc = t[win]
            if self.ctrl_t0 is None:
                self.ctrl_t0 = float(tc[0])
            self.ctrl_t1 = float(tc[-1])
            self.n_ctrl += len(th)
            if self.thr_prev is not None:
                th = np.concatenate(([self.thr_prev], th))
            self.thr_tv += float(np.sum(np.abs(np.diff(th))))
            self.thr_prev = float(th[-1])
        if self.has_nn and nn_pos is not None and len(nn_pos):
            self.nn_max = _mx(self.nn_max, float(np.max(nn_pos)))
            self.n_nn += len(nn_pos)

    def result(self, *, sim_s: Optional[float] = None, wall_s: Optional[float] = None) -> dict:
        out: dict = dict.fromkeys(("pos_rms_3d_m", "pos_max_3d_m", "pos_rms_xyz_m"))
        if self.n_win:
            out["pos_rms_3d_m"] = _f(math.sqrt(self.sq3 / self.n_win))
            out["pos_max_3d_m"] = _f(self.err_max)
            out["pos_rms_xyz_m"] = _list(np.sqrt(self.sq_xyz / self.n_win))
        for b, key in enumerate(("settle_5cm_s", "settle_10cm_s")):
            out[key] = 0.0 if not self.any_out[b] else (None if self.pending[b] else self.after_t[b])
        out["att_rms_rad"] = (_list(np.sqrt(self.att_sq / self.n_win))
                              if self.has_att and self.n_win else None)
        out["tilt_max_rad"] = _f(self.tilt_max) if self.has_tilt and self.n_tilt else None
        out["torque_tv_nm_s"] = out["thrust_tv_n_s"] = out["saturation_frac"] = None
        if self.has_ctrl:
            span = (self.ctrl_t1 - self.ctrl_t0) if self.n_ctrl > 1 else 0.0
            out["thrust_tv_n_s"] = _f(self.thr_tv / span) if span > 0 else None
        out["nn_out_max"] = ({"position": _f(self.nn_max) if self.n_nn else None, "attitude": None}
                             if self.has_nn else None)
        out["diverged"] = bool(self.diverged)
        out["sim_s"] = (_f(sim_s) if sim_s is not None else
                        (_f(self.t_last - self.t_first) if self.n else None))
        out["wall_s"] = _f(wall_s)
        out["window_start_s"] = self.ws
        out["unavailable"] = sorted(k for k in METRIC_KEYS if out.get(k) is None
                                    and k not in ("settle_5cm_s", "settle_10cm_s"))
        return out
