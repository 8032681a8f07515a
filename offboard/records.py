"""One run directory per flight of the daemon:

    flight.tlog    every MAVLink packet in and out (pymavlink-readable, written by the adapter)
    trace.csv      one row per position sample stepped on (offboard.daemon.TRACE_FIELDS):
                   state (ENU), reference, command, thrust_norm, q_ned_frd, sliding
                   variables, network output, weight norm
    metrics.json   offboard.metrics.tracking_metrics over the tracking phase, from telemetry
                   (what the daemon cannot observe, e.g. torques, is null and listed under
                   ``unavailable``), plus ``loop`` (achieved rate, period jitter,
                   telemetry-to-setpoint latency), ``daemon`` (counters, exit, phases)
    config.yaml    the effective configuration
    fig*.png       the figures of ``offboard sim`` (with matplotlib)
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Optional

import numpy as np

from .config import dump_config
from .daemon import PHASE_CODES, TRACE_FIELDS, Phase
from .metrics import tracking_metrics

TRACK_CODE = PHASE_CODES[Phase.TRACK]
MAX_PLOT_POINTS = 1000
FLIGHT_CODES = {PHASE_CODES[Phase.TAKEOFF], PHASE_CODES[Phase.TRACK]}


def trace_array(core) -> np.ndarray:
    if not core.trace:
        return np.zeros((0, len(TRACE_FIELDS)))
    return np.array(core.trace_rows(), dtype=float)


def col(tr: np.ndarray, *names) -> np.ndarray:
    idx = [TRACE_FIELDS.index(n) for n in names]
    return tr[:, idx] if len(idx) > 1 else tr[:, idx[0]]


def write_trace_csv(path: Path, tr: np.ndarray) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRACE_FIELDS)
        for row in tr.tolist():
            w.writerow([repr(v) if isinstance(v, float) else v for v in row])


def read_trace_csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)


def telemetry_metrics(core, tr: np.ndarray, wall_s: Optional[float] = None) -> dict:
    """Tracking metrics of the tracking phase, from the telemetry the daemon saw."""
    d = core.cfg.daemon
    sel = col(tr, "phase") == TRACK_CODE if len(tr) else np.zeros(0, bool)
    trk = tr[sel]
    if len(trk) < 2 or core.track_t0_tb is None:
        m = tracking_metrics(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                             window_start_s=d.metrics_start_s)
        m["diverged"] = None
        m["unavailable"] = sorted(set(m["unavailable"]) | {"diverged"})
        return m
    t = (col(trk, "time_boot_ms") - core.track_t0_tb) / 1000.0
    att = col(trk, "roll_rad", "pitch_rad", "yaw_rad")
    att_ref = col(trk, "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad")
    tilt = np.arccos(np.clip(np.cos(att[:, 0]) * np.cos(att[:, 1]), -1.0, 1.0))
    nn = np.linalg.norm(col(trk, "nn_x", "nn_y", "nn_z"), axis=1)
    m = tracking_metrics(t, col(trk, "pos_e_m", "pos_n_m", "pos_u_m"),
                         col(trk, "ref_e_m", "ref_n_m", "ref_u_m"),
                         window_start_s=d.metrics_start_s, att=att, att_ref=att_ref, att_t=t,
                         tilt=tilt, ctrl_t=t, torque=None, thrust=col(trk, "cmd_thrust_n"),
                         rotor_sat=None, nn_pos=nn, nn_att=None, sim_s=float(t[-1] - t[0]),
                         wall_s=wall_s)
    return m


def ground_truth_metrics(core, truth: dict) -> dict:
    """Tracking metrics of the SITL's ground truth (truth.npz) against the daemon's reference,
    aligned by the vehicle clock (time_boot_ms) over the same tracking window."""
    d = core.cfg.daemon
    if core.track_t0_tb is None or core.track_ref is None:
        return {"pos_rms_3d_m": None, "note": "no tracking phase"}
    tb = np.asarray(truth["time_boot_ms"], dtype=float)
    t = (tb - core.track_t0_tb) / 1000.0
    sel = (t >= 0.0) & (t < d.track_vehicle_s)
    t = t[sel]
    pos_ned = np.asarray(truth["pos_ned_m"], dtype=float)[sel]
    pos_enu = np.stack([pos_ned[:, 1], pos_ned[:, 0], -pos_ned[:, 2]], axis=1)
    ref = np.array([core.track_ref(float(x)).pos_enu_m for x in t]).reshape(-1, 3)
    return tracking_metrics(t, pos_enu, ref, window_start_s=d.metrics_start_s,
                            sim_s=float(t[-1] - t[0]) if len(t) else None)


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, (np.floating,)):
        return _clean(float(o))
    if isinstance(o, (np.integer,)):
        return int(o)
    return o


def write_run_dir(out: Path, core, loop_stats, *, url: str = "", wall_s: Optional[float] = None,
                  plots: bool = True, extra: Optional[dict] = None) -> dict:
    """Write trace.csv, metrics.json, config.yaml and the figures; returns the metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tr = trace_array(core)
    write_trace_csv(out / "trace.csv", tr)
    m = telemetry_metrics(core, tr, wall_s)
    m["source"] = "telemetry (LOCAL_POSITION_NED, ATTITUDE_QUATERNION) of the tracking phase"
    m["loop"] = {"tracking": loop_stats.summary({TRACK_CODE}), "all": loop_stats.summary(None),
                 "endpoint": loop_stats.endpoint}
    m["daemon"] = {"exit_code": core.exit_code, "reason": core.reason, "connect": url,
                   "phases": core.phase_times, "track_t0_time_boot_ms": core.track_t0_tb,
                   "takeoff_point_enu_m": core.origin_enu,
                   "time_base_us": getattr(loop_stats, "time_base_us", None), **core.stats()}
    if extra:
        m.update(extra)
    m = _clean(m)
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    (out / "config.yaml").write_text(dump_config(core.cfg))
    files = ["flight.tlog", "trace.csv", "metrics.json", "config.yaml"]
    if plots and len(tr):
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            plots = False
        if plots:
            files += write_figures(out, core, tr)
    m["_files"] = files
    return m


def write_figures(out: Path, core, tr: np.ndarray) -> list[str]:
    from . import plots as plotmod
    sel = np.isin(col(tr, "phase"), list(FLIGHT_CODES))
    fl = tr[sel]
    if len(fl) > MAX_PLOT_POINTS:           # a figure needs no more: keeps plotting fast
        fl = fl[::int(np.ceil(len(fl) / MAX_PLOT_POINTS))]
    if len(fl) < 2:
        return []
    t0 = core.track_t0_tb if core.track_t0_tb is not None else fl[0, 1]
    t = (col(fl, "time_boot_ms") - t0) / 1000.0
    data = {"t": t, "pos": col(fl, "pos_e_m", "pos_n_m", "pos_u_m"),
            "pos_ref": col(fl, "ref_e_m", "ref_n_m", "ref_u_m"),
            "att_t": t, "att": col(fl, "roll_rad", "pitch_rad", "yaw_rad"),
            "att_ref": col(fl, "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad"),
            "w_t": t, "pos_w_norm": col(fl, "w_norm"), "att_w_norm": None}
    return plotmod.figures(data, out, title="(offboard run, telemetry)")
