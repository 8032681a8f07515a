"""Flight metrics, computed from traces (numpy arrays, SI units).

One function for every producer: the in-process simulator (ground truth and commands), the
daemon (telemetry only: what it cannot observe is ``None`` and listed under ``unavailable``)
and the SITL (ground truth). Windows start at ``window_start_s`` (the paper's t = 2 s claim);
settling times are measured from t = 0 over the whole run.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

METRIC_KEYS = ("pos_rms_3d_m", "pos_max_3d_m", "pos_rms_xyz_m", "settle_5cm_s", "settle_10cm_s",
               "att_rms_rad", "tilt_max_rad", "torque_tv_nm_s", "thrust_tv_n_s",
               "saturation_frac", "nn_out_max", "diverged", "sim_s", "wall_s")


def settle_time(t: np.ndarray, err: np.ndarray, band: float) -> float | None:
    """Time after which ``err`` stays inside ``band`` (0 if always inside, None if never)."""
    outside = np.flatnonzero(~(err <= band))     # NaN counts as outside
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last >= len(t) - 1:
        return None
    return float(t[last + 1])


def total_variation_rate(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Sum of |x[k+1] - x[k]| per column, divided by the time span."""
    if len(t) < 2:
        return np.full(x.shape[1] if x.ndim > 1 else 1, np.nan)
    span = float(t[-1] - t[0])
    return np.sum(np.abs(np.diff(x, axis=0)), axis=0) / span


def _f(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _list(x) -> list | None:
    if x is None:
        return None
    return [_f(v) for v in np.asarray(x).ravel()]


def tracking_metrics(t: np.ndarray, pos: np.ndarray, pos_ref: np.ndarray, *,
                     window_start_s: float = 2.0,
                     att: np.ndarray | None = None, att_ref: np.ndarray | None = None,
                     att_t: np.ndarray | None = None, tilt: np.ndarray | None = None,
                     ctrl_t: np.ndarray | None = None, torque: np.ndarray | None = None,
                     thrust: np.ndarray | None = None, rotor_sat: np.ndarray | None = None,
                     nn_pos: np.ndarray | None = None, nn_att: np.ndarray | None = None,
                     diverged: bool | None = None, sim_s: float | None = None,
                     wall_s: float | None = None) -> dict[str, Any]:
    """The metrics dictionary of the flight-core issue. Arrays are (N,) or (N, 3).

    ``att``/``att_ref`` (roll, pitch, yaw) are sampled at ``att_t`` (default ``t``); the
    control channels (torque, thrust, rotor saturation) at ``ctrl_t``.
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(pos, dtype=float) - np.asarray(pos_ref, dtype=float)
    err3 = np.sqrt(np.sum(err * err, axis=1))
    win = t >= window_start_s
    out: dict[str, Any] = dict.fromkeys(("pos_rms_3d_m", "pos_max_3d_m", "pos_rms_xyz_m"))
    if np.any(win):
        ew = err[win]
        out["pos_rms_3d_m"] = _f(np.sqrt(np.mean(np.sum(ew * ew, axis=1))))
        out["pos_max_3d_m"] = _f(np.max(err3[win]))
        out["pos_rms_xyz_m"] = _list(np.sqrt(np.mean(ew * ew, axis=0)))
    out["settle_5cm_s"] = settle_time(t, err3, 0.05)
    out["settle_10cm_s"] = settle_time(t, err3, 0.10)
    awin = win if att_t is None else np.asarray(att_t, dtype=float) >= window_start_s
    if att is not None and att_ref is not None and np.any(awin):
        ea = (np.asarray(att)[awin, :2] - np.asarray(att_ref)[awin, :2])
        out["att_rms_rad"] = _list(np.sqrt(np.mean(ea * ea, axis=0)))
    else:
        out["att_rms_rad"] = None
    out["tilt_max_rad"] = _f(np.max(tilt)) if tilt is not None and len(tilt) else None
    out["torque_tv_nm_s"] = out["thrust_tv_n_s"] = out["saturation_frac"] = None
    if ctrl_t is not None:
        ctrl_t = np.asarray(ctrl_t, dtype=float)
        cw = ctrl_t >= window_start_s
        out["torque_tv_nm_s"] = (_list(total_variation_rate(ctrl_t[cw], np.asarray(torque)[cw]))
                                 if torque is not None and cw.sum() > 1 else None)
        out["thrust_tv_n_s"] = (_f(total_variation_rate(ctrl_t[cw], np.asarray(thrust)[cw, None])[0])
                                if thrust is not None and cw.sum() > 1 else None)
        out["saturation_frac"] = (_f(np.mean(np.asarray(rotor_sat)[cw]))
                                  if rotor_sat is not None and cw.any() else None)
    out["nn_out_max"] = None
    if nn_pos is not None or nn_att is not None:
        out["nn_out_max"] = {
            "position": _f(np.max(nn_pos)) if nn_pos is not None and len(nn_pos) else None,
            "attitude": _f(np.max(nn_att)) if nn_att is not None and len(nn_att) else None,
        }
    if diverged is None:
        diverged = bool(not np.all(np.isfinite(err3)) or np.any(err3 > 10.0)
                        or (tilt is not None and np.any(np.asarray(tilt) > math.pi / 2)))
    out["diverged"] = bool(diverged)
    out["sim_s"] = _f(sim_s) if sim_s is not None else (_f(t[-1] - t[0]) if len(t) else None)
    out["wall_s"] = _f(wall_s)
    out["window_start_s"] = window_start_s
    out["unavailable"] = sorted(k for k in METRIC_KEYS if out.get(k) is None
                                and k not in ("settle_5cm_s", "settle_10cm_s"))
    return out
