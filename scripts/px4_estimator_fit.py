#!/usr/bin/env python3
"""What a genuine PX4 SIH's estimator (EKF2) reports to an offboard link, measured on its
tlogs, and the ``sitl.noise`` parameters fitted to it (issue 14, item 2).

On the identification flight (``../shared/data/px4-sih/sysid_attitude_offboard.tlog``, which
carries SIH's truth, HIL_STATE_QUATERNION; its ``time_usec`` is 0, so the truth is aligned on
the tlog's arrival times) it prints, over the airborne part:

- the streams' rates and their arrival jitter;
- LOCAL_POSITION_NED - truth per NED axis: offset, the slow part's std and correlation time
  (1/e crossing of its autocorrelation, 10 Hz resampled) and the part above 0.5 Hz; the same
  for the velocity, and the velocity against the derivative of the estimate's own position;
- ATTITUDE - truth: best-fit lag, mean, slow std and correlation time, part above 0.5 Hz;

then the fitted ``sitl.noise`` values (pos/vel drift std and tau = the slow parts above, white
pos/vel/att std = the parts above 0.5 Hz, delay = the attitude and position lags, which are
within one 4 ms tick). On each daemon flight (``daemon_*/flight.tlog``, no truth there) it
prints what can be measured without the truth: stream rates and the velocity against the
derivative of the estimate's own position, which shows whether the velocity drift of the
identification flight is there too.

Only pymavlink and numpy.

    python scripts/px4_estimator_fit.py [--sysid TLOG] [--daemon DIR ...] [--bands-json PATH]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from pymavlink import mavutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from offboard.benchmarks.px4_fit import tlog_messages  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "px4-sih"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/px4-sih")
EARTH_R_M = 6371000.0
FS_HZ = 10.0            # resampling rate of the slow parts


READ_TYPES = ("HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
              "HIL_STATE_QUATERNION", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "NAMED_VALUE_INT")


def read(path: Path) -> dict:
    """{type: [(arrival_s, msg)]} of the autopilot's messages of READ_TYPES (the first PX4
    heartbeat's system) and the NAMED_VALUE_INT phase marks the sender wrote."""
    rec = tlog_messages(path, READ_TYPES)
    px4 = next(s for _, s, msg in rec["HEARTBEAT"] if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4)
    out: dict = {"_sys": px4}
    for t, rows in rec.items():
        kept = [(a, msg) for a, s, msg in rows if s == px4 or t == "NAMED_VALUE_INT"]
        if kept:
            out[t] = kept
    return out


def arr(recs, mtype, fields):
    rows = recs.get(mtype, [])
    return (np.array([a for a, _ in rows]),
            np.array([[getattr(m, f) for f in fields] for _, m in rows], dtype=float))


def euler_from_q(q):
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, np.unwrap(yaw)])


def slow_fast(t, x):
    """(std of the part below 0.5 Hz, its 1/e correlation time s, RMS of the part above
    0.5 Hz) of a demeaned error series sampled at times t."""
    tt = np.arange(t[0], t[-1], 1.0 / FS_HZ)
    xs = np.interp(tt, t, x - np.mean(x))
    n = len(xs)
    ac = np.correlate(xs, xs, "full")[n - 1:] / np.arange(n, 0, -1)
    ac = ac / ac[0]
    below = np.nonzero(ac < 1.0 / math.e)[0]
    tau = below[0] / FS_HZ if len(below) else float("nan")
    # the part above 0.5 Hz, from a 50 Hz resampling and an FFT mask
    t50 = np.arange(t[0], t[-1], 0.02)
    x50 = np.interp(t50, t, x - np.mean(x))
    spec = np.fft.rfft(x50)
    f = np.fft.rfftfreq(len(x50), 0.02)
    hi = np.fft.irfft(np.where(f >= 0.5, spec, 0), len(x50))
    lo = np.fft.irfft(np.where(f < 0.5, spec, 0), len(x50))
    return float(np.std(lo)), float(tau), float(np.sqrt(np.mean(hi * hi)))


def deriv_std(t, x, width_s=0.5):
    """std of the centred difference over width_s (how rough a drift is)."""
    h = width_s / 2.0
    tt = np.arange(t[0] + h, t[-1] - h, 0.02)
    return float(np.std((np.interp(tt + h, t, x) - np.interp(tt - h, t, x)) / (2 * h)))


def gm2_acf(lag_s, tau_s, smooth_s):
    """Autocorrelation of a first-order Gauss-Markov process (tau) through a first-order lag
    (smooth), the model of plant_sitl/noise.py GaussMarkov."""
    if smooth_s <= 0.0:
        return math.exp(-lag_s / tau_s)
    return ((tau_s * math.exp(-lag_s / tau_s) - smooth_s * math.exp(-lag_s / smooth_s))
            / (tau_s - smooth_s))


def fit_gm2(std, tau_1e, dstd, width_s=0.5):
    """(tau, smooth) of the model whose autocorrelation falls to 1/e at tau_1e and whose
    width_s-derivative has the std measured (dstd), by a grid over smooth."""
    best = None
    for sm in np.arange(0.0, 3.001, 0.05):
        taus = np.arange(max(0.1, sm + 0.05), 60.0, 0.05)
        taus = taus[np.abs(taus - sm) > 1e-6]
        acf = np.array([gm2_acf(tau_1e, ta, sm) for ta in taus])
        ta = float(taus[np.argmin(np.abs(acf - 1.0 / math.e))])
        d = std * math.sqrt(2.0 * (1.0 - gm2_acf(width_s, ta, sm))) / width_s
        err = abs(d - dstd)
        if best is None or err < best[0]:
            best = (err, ta, float(sm), d)
    return best[1], best[2], best[3]


BANDS_HZ = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
WHITE_FLOOR = 0.002     # m, m/s: the least white noise the fit gives (the filter needs some)


def band_rms(t, x):
    """RMS of a detrended error series in each band of BANDS_HZ (50 Hz resampling, FFT)."""
    t50 = np.arange(t[0], t[-1], 0.02)
    x50 = np.interp(t50, t, x - np.mean(x))
    x50 = x50 - np.polyval(np.polyfit(t50, x50, 1), t50)
    spec = np.fft.rfft(x50)
    f = np.fft.rfftfreq(len(x50), 0.02)
    p = 2.0 * np.abs(spec) ** 2 / len(x50) ** 2
    return np.array([math.sqrt(p[(f >= lo) & (f < hi)].sum()) for lo, hi in zip(BANDS_HZ, BANDS_HZ[1:])])


def model_band_rms(std, tau_s, smooth_s, white):
    """The same bands of the SITL's model (plant_sitl/noise.py): a Gauss-Markov process (std,
    tau) through a first-order lag (smooth; 0: none), plus white noise of std ``white``
    sampled at 50 Hz; analytic (the process's spectrum integrated over each band)."""
    sm = smooth_s if abs(smooth_s - tau_s) > 1e-9 * tau_s else tau_s * (1.0 - 1e-6)

    def cum(w):         # integral of 1 / ((1 + w^2 tau^2)(1 + w^2 sm^2)) dw from 0
        lag = sm * np.arctan(sm * w) if sm > 0.0 else 0.0
        return (tau_s * np.arctan(tau_s * w) - lag) / (tau_s ** 2 - sm ** 2)

    c = cum(2.0 * math.pi * np.array(BANDS_HZ)) / cum(1e12)
    return np.sqrt(std ** 2 * np.diff(c) + white ** 2 * np.diff(BANDS_HZ) / 25.0)


def _nelder_mead(f, x0, step=0.3, iterations=3000):
    n = len(x0)
    pts = [np.asarray(x0, float)] + [np.asarray(x0, float) + step * np.eye(n)[i] for i in range(n)]
    vals = [f(p) for p in pts]
    for _ in range(iterations):
        order = np.argsort(vals)
        pts, vals = [pts[i] for i in order], [vals[i] for i in order]
        c = np.mean(pts[:-1], axis=0)
        xr = c + (c - pts[-1])
        fr = f(xr)
        if fr < vals[0]:
            xe = c + 2.0 * (c - pts[-1])
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = c + 0.5 * (pts[-1] - c)
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0] + 0.5 * (p - pts[0]) for p in pts]
                vals = [f(p) for p in pts]
    i = int(np.argmin(vals))
    return pts[i], vals[i]


def fit_bands(target, std, tau0, smooth0=None):
    """(tau, smooth, white) of the model of stationary ``std`` whose band RMS matches
    ``target`` best (least squares on the logarithms, every band alike); ``smooth0`` None: a
    first-order process (no lag)."""
    target = np.asarray(target)

    def unpack(p):
        q = np.exp(p)
        return (q[0], q[1], q[2]) if smooth0 is not None else (q[0], 0.0, q[1])

    def cost(p):
        return float(np.sum((np.log(model_band_rms(std, *unpack(p))) - np.log(target)) ** 2))

    x0 = [tau0, smooth0, 0.005] if smooth0 is not None else [tau0, 0.005]
    p, _ = _nelder_mead(cost, np.log(x0))
    return unpack(p)


def _bands_line(label, b):
    return f"{label:58s}" + "  ".join(f"{x:7.4f}" for x in b)


def best_lag(t_ref, x_ref, t, x, lags=np.arange(-0.1, 0.3001, 0.002)):
    res = [np.std(x - np.interp(t - d, t_ref, x_ref)) for d in lags]
    i = int(np.argmin(res))
    return float(lags[i]), float(res[i])


def own_deriv_rms(t, pos, vel, width_s=0.5):
    h = width_s / 2.0
    tt = t[(t > t[0] + h) & (t < t[-1] - h)]
    d = (np.interp(tt + h, t, pos) - np.interp(tt - h, t, pos)) / (2 * h)
    return float(np.sqrt(np.mean((np.interp(tt, t, vel) - d) ** 2)))


def stream_table(recs, names):
    print("stream                  count  rate_Hz  median_dt_ms  p95_dt_ms   (vehicle stamps)")
    for name in names:
        rows = recs.get(name, [])
        if len(rows) < 3:
            continue
        stamp = "time_boot_ms" if hasattr(rows[0][1], "time_boot_ms") else None
        if stamp:
            t = np.array([getattr(m, stamp) for _, m in rows], dtype=float) / 1e3
        else:
            t = np.array([a for a, _ in rows])
        dt = np.diff(t)
        dt = dt[dt > 0]
        print(f"{name:22s} {len(rows):6d}  {len(rows) / (t[-1] - t[0]):7.1f}  "
              f"{1e3 * np.median(dt):12.2f}  {1e3 * np.percentile(dt, 95):9.2f}"
              + ("" if stamp else "   (arrival times)"))


def sysid_fit(path: Path) -> dict:
    recs = read(path)
    print(f"# {path.name}: PX4 system {recs['_sys']}")
    stream_table(recs, ["ATTITUDE", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"])
    marks = {m.value: m.time_boot_ms / 1e3 for _, m in recs.get("NAMED_VALUE_INT", [])
             if m.name == "phase"}
    lp_a, lp = arr(recs, "LOCAL_POSITION_NED", ["time_boot_ms", "x", "y", "z", "vx", "vy", "vz"])
    h_a, h = arr(recs, "HIL_STATE_QUATERNION", ["lat", "lon", "alt", "vx", "vy", "vz"])
    hq = np.array([m.attitude_quaternion for _, m in recs["HIL_STATE_QUATERNION"]], dtype=float)
    at_a, at = arr(recs, "ATTITUDE", ["time_boot_ms", "roll", "pitch", "yaw"])
    # airborne: from the climb's start to the end of the last settle (2 s after the pitch chirp)
    v0, v1 = marks[1], marks[14] + 2.0
    a0 = np.interp(v0, lp[:, 0] / 1e3, lp_a)
    a1 = np.interp(v1, lp[:, 0] / 1e3, lp_a)
    lat0, lon0, alt0 = h[0, 0] * 1e-7, h[0, 1] * 1e-7, h[0, 2] * 1e-3
    h_ned = np.column_stack([np.radians(h[:, 0] * 1e-7 - lat0) * EARTH_R_M,
                             np.radians(h[:, 1] * 1e-7 - lon0) * EARTH_R_M * math.cos(math.radians(lat0)),
                             -(h[:, 2] * 1e-3 - alt0)])
    h_v = h[:, 3:6] / 100.0
    sel = (lp_a >= a0) & (lp_a <= a1)
    t = lp_a[sel]
    print(f"\n## LOCAL_POSITION_NED - truth, airborne {v0:.1f}-{v1:.1f} vehicle s ({sel.sum()} samples)")
    print("axis  offset_m  slow_std_m  slow_tau_s  above0.5Hz_m | vel_offset  slow_std_m_s  "
          "corr_pos  gain_1/s  rest_slow_std_m_s  rest_tau_s  above0.5Hz_m_s  lag_ms | "
          "vel_vs_own_pos_deriv_m_s (truth: same)")
    print("  (velocity error = offset + gain x position error + rest; corr_pos: its correlation "
          "with the position error)")
    fit = {"pos_drift_std_m": [], "pos_drift_tau_s": [], "pos_drift_smooth_s": [], "pos_std_m": [],
           "pos_drift_deriv_m_s": [], "pos_drift_model_deriv_m_s": [],
           "vel_drift_pos_gain_per_s": [], "vel_drift_std_m_s": [], "vel_drift_tau_s": [],
           "vel_std_m_s": []}
    slow_taus = []
    pos_bands, vel_bands = [], []
    for k, name in enumerate("NED"):
        dp = lp[sel, 1 + k] - np.interp(t, h_a, h_ned[:, k])
        dv = lp[sel, 4 + k] - np.interp(t, h_a, h_v[:, k])
        ps, pt, pf = slow_fast(t, dp)
        pd = deriv_std(t, dp)
        p_tau, p_sm, p_d = fit_gm2(ps, pt, pd)
        fit["pos_drift_deriv_m_s"].append(pd)
        fit["pos_drift_model_deriv_m_s"].append(p_d)
        # the velocity error is mostly the position drift times a gain; what is left is
        # fitted as an independent drift
        X = np.column_stack([np.ones_like(dp), dp - np.mean(dp)])
        coef = np.linalg.lstsq(X, dv, rcond=None)[0]
        corr = float(np.corrcoef(dp, dv)[0, 1])
        vs, vt, vf = slow_fast(t, dv - X @ coef)
        pos_bands.append(band_rms(t, dp))
        vel_bands.append(band_rms(t, dv - X @ coef))
        vs_all, _, _ = slow_fast(t, dv)
        lag, _ = best_lag(h_a, h_v[:, k], t, lp[sel, 4 + k])
        own = own_deriv_rms(t, lp[sel, 1 + k], lp[sel, 4 + k])
        hsel = (h_a >= a0) & (h_a <= a1)
        own_truth = own_deriv_rms(h_a[hsel], h_ned[hsel, k], h_v[hsel, k])
        print(f"{name}     {np.mean(dp):+8.3f}  {ps:10.3f}  {pt:10.1f}  {pf:12.4f} | {np.mean(dv):+10.3f}  "
              f"{vs_all:12.3f}  {corr:+5.2f}  {coef[1]:8.3f}  {vs:10.3f}  {vt:10.1f}  {vf:14.4f}  "
              f"{1e3 * lag:6.0f} | {own:.3f} ({own_truth:.3f})")
        fit["vel_drift_pos_gain_per_s"].append(float(coef[1]))
        fit["pos_drift_std_m"].append(ps)
        slow_taus.append(pt)
        fit["pos_drift_tau_s"].append(p_tau)
        fit["pos_drift_smooth_s"].append(p_sm)
        fit["pos_std_m"].append(pf)
        fit["vel_drift_std_m_s"].append(vs)
        fit["vel_drift_tau_s"].append(vt)
        fit["vel_std_m_s"].append(vf)
    print("position drift's roughness: std of its 0.5 s derivative N/E/D "
          + " / ".join(f"{x:.3f}" for x in fit["pos_drift_deriv_m_s"]) + " m/s; the fitted model's "
          + " / ".join(f"{x:.3f}" for x in fit["pos_drift_model_deriv_m_s"])
          + " (a first-order process of the same std and 1/e time: "
          + " / ".join(f"{s * math.sqrt(2 * (1 - math.exp(-0.5 / t))) / 0.5:.3f}"
                       for s, t in zip(fit["pos_drift_std_m"], slow_taus)) + ")")
    # N and E pooled: which horizontal axis drifts more differs from flight to flight (the
    # daemon flights' truth-free figure below has N above E, this flight E above N), so the
    # SITL gets one horizontal process: RMS std, mean 1/e time, RMS roughness, mean gains
    h_std = float(np.sqrt(np.mean(np.square(fit["pos_drift_std_m"][:2]))))
    h_t1e = float(np.mean(slow_taus[:2]))
    h_d = float(np.sqrt(np.mean(np.square(fit["pos_drift_deriv_m_s"][:2]))))
    h_tau, h_sm, h_md = fit_gm2(h_std, h_t1e, h_d)
    pooled = {"pos_drift_std_m": h_std, "pos_drift_tau_s": h_tau, "pos_drift_smooth_s": h_sm,
              "vel_drift_pos_gain_per_s": float(np.mean(fit["vel_drift_pos_gain_per_s"][:2])),
              "vel_drift_std_m_s": float(np.sqrt(np.mean(np.square(fit["vel_drift_std_m_s"][:2])))),
              "vel_drift_tau_s": float(np.mean(fit["vel_drift_tau_s"][:2])),
              "pos_std_m": float(np.sqrt(np.mean(np.square(fit["pos_std_m"][:2])))),
              "vel_std_m_s": float(np.sqrt(np.mean(np.square(fit["vel_std_m_s"][:2]))))}
    print(f"horizontal (N, E pooled): drift std {h_std:.3f} m, 1/e {h_t1e:.1f} s, roughness "
          f"{h_d:.3f} m/s -> tau {h_tau:.2f} s, smooth {h_sm:.2f} s (model roughness {h_md:.3f})")
    for key, v in pooled.items():
        fit[key] = [v, v, fit[key][2]]
    band_refit(fit, pos_bands, vel_bands)
    # a latency between the truth's stream and LOCAL_POSITION_NED would show as a position
    # error of latency x velocity: the drift would shrink as the truth is shifted towards it
    print("truth shifted by L (s): horizontal (N, E pooled) slow drift std m; a latency L0 "
          "would leave its minimum at L0")
    shifts = (-0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2)
    row = []
    for L in shifts:
        stds = [slow_fast(t, lp[sel, 1 + k] - np.interp(t - L, h_a, h_ned[:, k]))[0] for k in range(2)]
        row.append(float(np.sqrt(np.mean(np.square(stds)))))
    print("    " + "  ".join(f"{L:+.2f}: {x:.3f}" for L, x in zip(shifts, row)))
    v_true = [np.interp(t, h_a, h_v[:, k]) for k in range(3)]
    print("    truth speed RMS N/E/D " + " / ".join(f"{np.sqrt(np.mean(v * v)):.2f}" for v in v_true)
          + " m/s: 10 ms of latency is " + " / ".join(f"{0.01 * np.sqrt(np.mean(v * v)) * 1e3:.1f}"
                                                      for v in v_true) + " mm")
    fit["drift_vs_truth_shift"] = dict(zip(shifts, row))
    truth_e = euler_from_q(hq)
    sel = (at_a >= a0) & (at_a <= a1)
    ta = at_a[sel]
    print("\n## ATTITUDE - truth (rad), same window")
    print("axis   lag_ms  mean_rad  slow_std_rad  slow_tau_s  above0.5Hz_rad")
    att_hi = []
    for k, name in enumerate(("roll", "pitch", "yaw")):
        est = at[sel, 1 + k] if k < 2 else np.unwrap(at[sel, 3])
        lag, _ = best_lag(h_a, truth_e[:, k], ta, est)
        d = est - np.interp(ta, h_a, truth_e[:, k])
        if k == 2:
            d = (d + math.pi) % (2 * math.pi) - math.pi
        s, tau, f = slow_fast(ta, d)
        print(f"{name:5s}  {1e3 * lag:6.0f}  {np.mean(d):+8.4f}  {s:12.4f}  {tau:10.1f}  {f:14.4f}")
        if k < 2:
            att_hi.append(f)
    fit["att_std_rad"] = float(np.mean(att_hi))
    return fit


def band_refit(fit: dict, pos_bands: list, vel_bands: list) -> None:
    """The errors' spectra against the model's, and the parameters the spectra fix (in ``fit``).

    The time-domain fit above takes everything above 0.5 Hz for white noise, on top of the
    drifts' own content there, and fits D's drift to its 0.5 s roughness; PX4's spectra say
    both give the SITL more above 0.5 Hz than EKF2 reports (white: 2 x at 5-10 Hz; D: 1.6 to
    10 x from 0.5 to 10 Hz). So the white noises, D's drift (tau, smooth) and the velocity
    drift's tau come from a least-squares fit of the band RMS (logarithms, 0.02-10 Hz, each
    drift's std kept at its slow std above; white at least WHITE_FLOOR for the velocity). The
    horizontal drift's tau and smooth stay the time-domain fit's: the two fits are within 20 %
    of PX4's bands from 0.1 to 1 Hz, on opposite sides, and the time-domain one also keeps the
    measured 0.5 s roughness and 1/e time (docs/px4-sih-model.md: the closed-loop predictions of
    the daemon flights do not tell them apart)."""
    pos_h, vel_h = (np.sqrt((np.square(b[0]) + np.square(b[1])) / 2.0) for b in (pos_bands, vel_bands))
    fit["bands"] = {"bands_hz": list(BANDS_HZ), "position_h_m": pos_h.tolist(),
                    "position_d_m": np.asarray(pos_bands[2]).tolist(),
                    "velocity_h_m_s": vel_h.tolist(), "velocity_d_m_s": np.asarray(vel_bands[2]).tolist()}
    print("\n## error spectra: RMS per band (m, m/s); PX4 = LOCAL_POSITION_NED - truth, N and E pooled")
    print(f"{'band Hz':58s}" + "  ".join(f"{lo:g}-{hi:g}".rjust(7) for lo, hi in zip(BANDS_HZ, BANDS_HZ[1:])))
    rows = (("position H", pos_h, 0, "pos"), ("position D", pos_bands[2], 2, "pos"),
            ("velocity H (minus g x drift)", vel_h, 0, "vel"),
            ("velocity D (minus g x drift)", vel_bands[2], 2, "vel"))
    for label, target, k, kind in rows:
        axes = (0, 1) if k == 0 else (2,)       # N and E pooled, D its own
        if kind == "pos":
            std, tau, sm, white = (fit["pos_drift_std_m"][k], fit["pos_drift_tau_s"][k],
                                   fit["pos_drift_smooth_s"][k], fit["pos_std_m"][k])
            b_tau, b_sm, b_white = fit_bands(target, std, tau, max(sm, 0.3))
            if k == 2:
                fit["pos_drift_tau_s"][2], fit["pos_drift_smooth_s"][2] = b_tau, b_sm
            for j in axes:
                fit["pos_std_m"][j] = b_white
            new = (std, fit["pos_drift_tau_s"][k], fit["pos_drift_smooth_s"][k], fit["pos_std_m"][k])
        else:
            std, tau, white = fit["vel_drift_std_m_s"][k], fit["vel_drift_tau_s"][k], fit["vel_std_m_s"][k]
            sm = 0.0
            b_tau, b_sm, b_white = fit_bands(target, std, tau)
            for j in axes:
                fit["vel_drift_tau_s"][j] = b_tau
                fit["vel_std_m_s"][j] = max(b_white, WHITE_FLOOR)
            new = (std, b_tau, 0.0, fit["vel_std_m_s"][k])
        print(_bands_line(f"{label}: PX4", target))
        print(_bands_line(f"  time-domain fit (tau {tau:.2f}, smooth {sm:.2f}, white {white:.4f})",
                          model_band_rms(std, tau, sm, white)))
        print(_bands_line(f"  band fit (tau {b_tau:.2f}, smooth {b_sm:.2f}, white {b_white:.4f})",
                          model_band_rms(std, b_tau, b_sm, b_white)))
        print(_bands_line(f"  sitl.noise (tau {new[1]:.2f}, smooth {new[2]:.2f}, white {new[3]:.4f})",
                          model_band_rms(*new)))


def daemon_figures(folder: Path, sysid_own: list | None) -> None:
    recs = read(folder / "flight.tlog")
    print(f"\n# {folder.name}: PX4 system {recs['_sys']} (no truth in this tlog)")
    stream_table(recs, ["ATTITUDE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED"])
    lp_a, lp = arr(recs, "LOCAL_POSITION_NED", ["time_boot_ms", "x", "y", "z", "vx", "vy", "vz"])
    t = lp[:, 0] / 1e3
    # airborne: above 0.3 m over the first sample
    up = -(lp[:, 3] - lp[0, 3])
    sel = up > 0.3
    t, lp = t[sel], lp[sel]
    own = [own_deriv_rms(t, lp[:, 1 + k], lp[:, 4 + k]) for k in range(3)]
    extra = ("" if sysid_own is None else
             "  (identification flight: " + " / ".join(f"{x:.3f}" for x in sysid_own) + ")")
    print(f"airborne {t[0]:.1f}-{t[-1]:.1f} vehicle s: velocity vs the derivative of its own position "
          f"(0.5 s), N/E/D RMS " + " / ".join(f"{x:.3f}" for x in own) + " m/s" + extra)
    gps_drift(recs, lp_a[sel], lp)


GPS_WHITE_M = 0.2       # SIH's simulated GPS: generate_wgn() * 0.2 m on lat and on lon
GPS_MEAN_N = 8          # GPS_RAW_INT samples averaged (about 1 s at 8 Hz)


def gps_local(recs, lp_a, lp):
    """GPS_RAW_INT in EKF2's local frame: (arrival times, north m, east m) from 3 s after the
    first LOCAL_POSITION_NED arrival (``lp_a``, rows time_boot_ms, x, y, ...) to 3 s before the
    last; None without GPS. EKF2's origin is its global estimate (GLOBAL_POSITION_INT) minus
    its local one at the same vehicle time."""
    g_a, g = arr(recs, "GPS_RAW_INT", ["lat", "lon"])
    gp = recs.get("GLOBAL_POSITION_INT", [])
    if len(g_a) < 4 * GPS_MEAN_N or len(gp) < 3:
        return None
    tb, x, y = lp[:, 0], lp[:, 1], lp[:, 2]
    gpa = np.array([[m.time_boot_ms, m.lat * 1e-7, m.lon * 1e-7] for _, m in gp])
    lat0 = float(np.median(gpa[:, 1] - np.degrees(np.interp(gpa[:, 0], tb, x) / EARTH_R_M)))
    coslat = math.cos(math.radians(lat0))
    lon0 = float(np.median(gpa[:, 2] - np.degrees(np.interp(gpa[:, 0], tb, y) / (EARTH_R_M * coslat))))
    s = (g_a > lp_a[0] + 3.0) & (g_a < lp_a[-1] - 3.0)
    gn = np.radians(g[s, 0] * 1e-7 - lat0) * EARTH_R_M
    ge = np.radians(g[s, 1] * 1e-7 - lon0) * EARTH_R_M * coslat
    return g_a[s], gn, ge


def gps_drift(recs, lp_a, lp) -> None:
    """No truth in the daemon flights, but GPS_RAW_INT is SIH's GPS: the truth plus white
    noise of 0.2 m per horizontal axis (PX4's simulated GPS, generate_wgn() * 0.2). So the
    estimate minus GPS, averaged over GPS_MEAN_N samples, with the white part's variance
    (0.2^2 / N) taken off, is the estimate's slow drift at the daemon's speeds (a proxy: EKF2
    fused the same GPS samples, so the figure is somewhat low)."""
    local = gps_local(recs, lp_a, lp)
    if local is None:
        print("no GPS_RAW_INT / GLOBAL_POSITION_INT to compare with")
        return
    g_t, gn, ge = local
    out = []
    for k, gk in ((1, gn), (2, ge)):
        d = np.interp(g_t, lp_a, lp[:, k]) - gk
        sm = np.convolve(d - np.mean(d), np.ones(GPS_MEAN_N) / GPS_MEAN_N, "valid")
        out.append(math.sqrt(max(np.var(sm) - GPS_WHITE_M ** 2 / GPS_MEAN_N, 0.0)))
    speed = np.sqrt(np.mean(lp[:, 4] ** 2 + lp[:, 5] ** 2))
    print(f"estimate - GPS ({len(g_t)} GPS samples, {GPS_MEAN_N}-sample means, 0.2 m white "
          f"taken off): slow drift N / E {out[0]:.3f} / {out[1]:.3f} m, pooled "
          f"{math.sqrt(np.mean(np.square(out))):.3f} m at {speed:.2f} m/s horizontal RMS")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sysid", type=Path, default=DATA / "sysid_attitude_offboard.tlog")
    ap.add_argument("--daemon", type=Path, action="append", default=None,
                    help="a daemon flight folder with flight.tlog (repeatable; default: the "
                         "three daemon_* folders beside the identification flight)")
    ap.add_argument("--bands-json", type=Path, default=None,
                    help="write the identification flight's error band RMS here (the test data "
                         "of tests/sitl/test_estimator_spectrum.py)")
    args = ap.parse_args(argv)
    if not args.sysid.is_file():
        print(f"no such tlog: {args.sysid}", file=sys.stderr)
        return 2
    fit = sysid_fit(args.sysid)
    if args.bands_json is not None:
        import hashlib
        import json
        sha = hashlib.sha256(args.sysid.read_bytes()).hexdigest()
        out = {"source": f"{args.sysid.name} (sha256 {sha})", "made_by": "scripts/px4_estimator_fit.py --bands-json",
               "what": "RMS per band of LOCAL_POSITION_NED - SIH truth (N and E pooled as h; the "
                       "velocity's minus its fitted gain x the position error), airborne part",
               **fit["bands"]}
        args.bands_json.write_text(json.dumps(out, indent=1) + "\n")
    print("\n## sitl.noise fitted (configs/px4-sih.yaml; N and E pooled, D its own)")
    for key in ("pos_std_m", "vel_std_m_s", "pos_drift_std_m", "pos_drift_tau_s", "pos_drift_smooth_s",
                "vel_drift_pos_gain_per_s", "vel_drift_std_m_s", "vel_drift_tau_s"):
        v = fit[key]
        print(f"    {key}: [" + ", ".join(f"{x:.3g}" for x in v) + "]")
    print(f"    att_std_rad: {fit['att_std_rad']:.3g}")
    # the identification flight's own-derivative figure, for the daemon flights' comparison
    recs = read(args.sysid)
    lp_a, lp = arr(recs, "LOCAL_POSITION_NED", ["time_boot_ms", "x", "y", "z", "vx", "vy", "vz"])
    marks = {m.value: m.time_boot_ms / 1e3 for _, m in recs.get("NAMED_VALUE_INT", []) if m.name == "phase"}
    t = lp[:, 0] / 1e3
    s = (t >= marks[1]) & (t <= marks[14] + 2.0)
    sysid_own = [own_deriv_rms(t[s], lp[s, 1 + k], lp[s, 4 + k]) for k in range(3)]
    folders = args.daemon if args.daemon is not None else sorted(DATA.glob("daemon_*"))
    for d in folders:
        if not (d / "flight.tlog").is_file():
            print(f"{d}: missing flight.tlog", file=sys.stderr)
            return 2
        daemon_figures(d, sysid_own)
    return 0


if __name__ == "__main__":
    sys.exit(main())
