#!/usr/bin/env python3
"""Identification figures of a genuine PX4 SIH's inner loop, from its tlogs (issue 14).

Reads the identification flight ``sysid_attitude_offboard.tlog`` of
``../shared/data/px4-sih/`` (how it was made and how its phases are marked: that folder's
README.md) and prints, on PX4's own telemetry:

- per attitude step (roll, pitch; the 0.2 rad ones are the issue's): the best-fit pure delay
  of ATTITUDE behind the SET_ATTITUDE_TARGET stream, the times from the step in the target to
  10 % and 90 % of the change on ATTITUDE, the 10-90 % rise time and the overshoot;
- per 5 s window of the roll and pitch chirps: amplitude ratio and phase of ATTITUDE against the
  target (cross-spectrum over the window's excited band);
- the telemetry streams' rates and latencies (arrival time against the vehicle stamp, above the
  fastest arrival), and the setpoint round trip (a step sent -> the same step in PX4's
  ATTITUDE_TARGET echo);
- the estimator's lag and noise: ATTITUDE and LOCAL_POSITION_NED against SIH's truth,
  HIL_STATE_QUATERNION (time_usec is 0 there: aligned on the tlog's arrival times).

With ``--daemon DIR`` (repeatable) it reads a flight of this project's daemon on PX4
(``DIR/flight.tlog``, ``DIR/config.yaml``, ``DIR/metrics.json``) and prints the position RMS
over the tracking phase against the reference the daemon flew, beside ``metrics.json``, and the
horizontal position error's spectrum peak above 0.5 Hz per axis.

Only pymavlink and numpy (and, for ``--daemon``, the project's own config and trajectory
modules, so the reference is the one the daemon flew).

    python scripts/px4_sysid_figures.py [--sysid PATH] [--daemon DIR ...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from pymavlink import mavutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# the step and chirp figures' helpers that offboard bench px4-fit took from this script: one copy
from offboard.benchmarks.px4_fit import (_detrend, _first_cross, _ms, chirp_transfer,  # noqa: E402
                                         find_steps, spectrum_peak)
from offboard.benchmarks.px4_fit import tlog_messages  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "px4-sih"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/px4-sih")

PHASES = {1: "climb", 2: "hover", 3: "roll_steps", 4: "roll_steps_settle", 5: "pitch_steps",
          6: "pitch_steps_settle", 7: "yaw_steps", 8: "yaw_steps_settle", 9: "thrust_steps",
          10: "thrust_steps_settle", 11: "roll_chirp", 12: "roll_chirp_settle", 13: "pitch_chirp",
          14: "pitch_chirp_settle"}
EARTH_R_M = 6371000.0


# ----------------------------------------------------------------------------- reading

def px4_sysid(recs: dict) -> int:
    for _, src, msg in recs.get("HEARTBEAT", []):
        if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:
            return src
    raise SystemExit("no PX4 HEARTBEAT (autopilot 12) in the tlog")


def euler_from_q(q) -> np.ndarray:
    """(N, 4) w, x, y, z -> (N, 3) roll, pitch, yaw (ZYX), rad."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def series(recs, mtype, src, fields, stamp="time_boot_ms"):
    """(arrival_s, vehicle_s or None, values (N, k)) of one stream from one system."""
    rows = [(a, m) for a, s, m in recs[mtype] if s == src]
    arr = np.array([a for a, _ in rows])
    veh = None if stamp is None else np.array([getattr(m, stamp) for _, m in rows], dtype=float)
    if veh is not None:
        veh = veh / (1000.0 if stamp == "time_boot_ms" else 1e6)
    vals = np.array([[_field(m, f) for f in fields] for _, m in rows], dtype=float)
    return arr, veh, vals


def _field(m, f):
    if "[" in f:
        name, i = f[:-1].split("[")
        return getattr(m, name)[int(i)]
    return getattr(m, f)


def unwrap_yaw(e):
    e = e.copy()
    e[:, 2] = np.unwrap(e[:, 2])
    return e


# ----------------------------------------------------------------------------- clocks

class VehicleClock:
    """Arrival (host) time against vehicle time: the lower envelope of one stream's
    (arrival - stamp), the minimum of each 0.5 s bin, interpolated between bins. SIH ran at
    about 0.99x real time and slowed further under host load (the offset is not a line), so
    the envelope is local. latency_ms(arrival, stamp) is the delay above the fastest arrival
    of that stream nearby; vehicle_of(arrival) maps arrival times to vehicle time."""

    def __init__(self, arrival, vehicle, bin_s=0.5):
        off = arrival - vehicle
        idx = np.floor((vehicle - vehicle.min()) / bin_s).astype(int)
        xs, ys = [], []
        for k in np.unique(idx):
            sel = np.nonzero(idx == k)[0]
            j = sel[np.argmin(off[sel])]
            xs.append(vehicle[j])
            ys.append(off[j])
        self.t_env, self.off_env = np.array(xs), np.array(ys)
        self.arr_env = self.t_env + self.off_env

    def arrival_of(self, vehicle):
        return vehicle + np.interp(vehicle, self.t_env, self.off_env)

    def vehicle_of(self, arrival):
        return np.interp(arrival, self.arr_env, self.t_env)

    def latency_ms(self, arrival, vehicle):
        return 1e3 * (arrival - self.arrival_of(vehicle))

    def rate_factor(self, t0, t1):
        """Vehicle seconds per host second between vehicle times t0 and t1."""
        return (t1 - t0) / (self.arrival_of(t1) - self.arrival_of(t0))


# ----------------------------------------------------------------------------- figures

def best_delay(tu, u, ty, y, t0, t1, delays_s=np.arange(0.0, 0.5001, 0.002), demean=False):
    """Pure delay d minimising RMS(y(t) - u(t - d)) for t in [t0, t1] (with ``demean`` the
    standard deviation, a constant bias apart); (d, rms at d, rms at 0)."""
    sel = (ty >= t0) & (ty <= t1)
    tt, yy = ty[sel], y[sel]

    def err(d):
        r = yy - np.interp(tt - d, tu, u)
        return np.std(r) if demean else np.sqrt(np.mean(r * r))
    rms = np.array([err(d) for d in delays_s])
    k = int(np.argmin(rms))
    return float(delays_s[k]), float(rms[k]), float(rms[0])


def phase_windows(marks):
    """[(id, name, start_s, end_s)] in vehicle time from the NAMED_VALUE_INT 'phase' marks."""
    marks = sorted(marks)
    out = []
    for i, (t, pid) in enumerate(marks):
        end = marks[i + 1][0] if i + 1 < len(marks) else math.inf
        out.append((pid, PHASES.get(pid, str(pid)), t, end))
    return out


def step_figures(tu, u, ty, y, t_step, step, hold_s, max_delay_s=0.5):
    """Against the commanded change ``step`` (the target's jump at t_step): the times from the
    step to 10 % and 90 % of it on y, the 10-90 % rise, the overshoot (peak beyond the step, %;
    negative: the peak stayed short of it), the final change (last 0.35 s of the hold) and
    the best-fit delay over the step's window. The target keeps moving after the jump (the
    sender's hold law), which is why the final change is not the step."""
    base = float(np.mean(y[(ty >= t_step - 0.1) & (ty < t_step)]))
    fin_sel = (ty >= t_step + hold_s - 0.35) & (ty < t_step + hold_s - 0.02)
    change = float(np.mean(y[fin_sel])) - base
    win = (ty >= t_step) & (ty < t_step + hold_s - 0.02)
    tt, frac = ty[win] - t_step, (y[win] - base) / step
    t10 = _first_cross(tt, frac, 0.1)
    t90 = _first_cross(tt, frac, 0.9)
    over = 100.0 * (float(np.max(frac)) - 1.0)
    d, r, _ = best_delay(tu, u, ty, y, t_step - 0.2, t_step + hold_s - 0.02,
                         delays_s=np.arange(0.0, max_delay_s + 1e-9, 0.002))
    return dict(t10=t10, t90=t90, rise=(t90 - t10) if t10 is not None and t90 is not None else None,
                overshoot_pct=over, change=change, delay=d, delay_rms=r)


def chirp_windows(tu, u, ty, y, spans, fs=200.0):
    """Per (a, b) span of vehicle time: (f_lo, f_hi, f_centre, amplitude ratio, phase deg
    (unwrapped across the windows), equivalent delay ms). The band is the excited one (bins
    with more than 10 % of the window's peak target power), frequencies in vehicle time."""
    rows = []
    prev = 0.0
    for a, b in spans:
        fb, H, fc = chirp_transfer(tu, u, ty, y, a, b, fs)
        ph = math.degrees(math.atan2(H.imag, H.real))
        while ph - prev > 180.0:
            ph -= 360.0
        prev = ph
        rows.append((float(fb.min()), float(fb.max()), fc, float(abs(H)), ph, -ph / 360.0 / fc * 1e3))
    return rows


def highpass_rms(t, x, f_cut=0.5, fs=50.0):
    """RMS of the part of x above f_cut (uniform resampling, FFT mask)."""
    tg = np.arange(t[0], t[-1], 1.0 / fs)
    xg = _detrend(np.interp(tg, t, x))
    X = np.fft.rfft(xg)
    f = np.fft.rfftfreq(len(xg), 1.0 / fs)
    X[f < f_cut] = 0.0
    return float(np.sqrt(np.mean(np.fft.irfft(X, len(xg)) ** 2)))


# ----------------------------------------------------------------------------- sysid flight

TYPES = {"HEARTBEAT", "ATTITUDE", "ATTITUDE_TARGET", "SET_ATTITUDE_TARGET", "LOCAL_POSITION_NED",
         "HIL_STATE_QUATERNION", "ACTUATOR_OUTPUT_STATUS", "EXTENDED_SYS_STATE", "NAMED_VALUE_INT",
         "ATTITUDE_QUATERNION"}


def sysid_report(path: Path) -> None:
    recs = tlog_messages(path, TYPES)
    sys_id = px4_sysid(recs)
    print(f"# {path.name}: PX4 system {sys_id}")

    att_arr, att_t, att_q = series(recs, "ATTITUDE", sys_id, ["roll", "pitch", "yaw"])
    att = unwrap_yaw(att_q)
    clock = VehicleClock(att_arr, att_t)
    sp_rows = [(a, m) for a, s, m in recs["SET_ATTITUDE_TARGET"] if m.target_system == sys_id]
    sp_arr = np.array([a for a, _ in sp_rows])
    sp_t = np.array([m.time_boot_ms for _, m in sp_rows], dtype=float) / 1000.0
    sp = unwrap_yaw(euler_from_q([m.q for _, m in sp_rows]))
    sp_thr = np.array([m.thrust for _, m in sp_rows])
    marks = [(m.time_boot_ms / 1000.0, m.value) for _, _, m in recs["NAMED_VALUE_INT"]
             if m.name.rstrip("\x00") == "phase"]
    phases = phase_windows(marks)
    ph = {name: (t0, t1) for _, name, t0, t1 in phases}
    print("phases (vehicle s): " + ", ".join(f"{n} {a:.2f}" for _, n, a, _ in phases))
    print("vehicle time per host second, per phase: " + ", ".join(
        f"{n} {clock.rate_factor(a, b if math.isfinite(b) else att_t[-1]):.3f}" for _, n, a, b in phases))

    # --- steps
    print("\n## Attitude steps: ATTITUDE against the SET_ATTITUDE_TARGET stream (vehicle time)")
    print("axis   t_step_s  step_rad  final_rad  t10_ms  t90_ms  rise10-90_ms  overshoot_%  "
          "delay_ms  resid_rad")
    step_sets = {}
    for axis, name, hold in ((0, "roll", 1.2), (1, "pitch", 1.2), (2, "yaw", 2.0)):
        t0 = ph[f"{name}_steps"][0]
        t1 = ph[f"{name}_steps_settle"][1]
        steps = find_steps(sp_t, sp[:, axis], t0, t1)
        rows = []
        for ts, before, after in steps:
            f = step_figures(sp_t, sp[:, axis], att_t, att[:, axis], ts, after - before, hold,
                             max_delay_s=1.0 if axis == 2 else 0.5)
            rows.append((ts, after - before, f))
            print(f"{name:6s} {ts:8.3f}  {after - before:+8.3f}  {f['change']:+9.3f}  "
                  f"{_ms(f['t10']):>6s}  {_ms(f['t90']):>6s}  {_ms(f['rise']):>12s}  "
                  f"{f['overshoot_pct']:11.1f}  {1e3 * f['delay']:8.0f}  {f['delay_rms']:9.4f}")
        step_sets[name] = rows
        d, r, r0 = best_delay(sp_t, sp[:, axis], att_t, att[:, axis], t0, t1,
                              delays_s=np.arange(0.0, 1.0 if axis == 2 else 0.5, 0.002))
        print(f"{name:6s} whole phase {t0:.2f}-{t1:.2f} s: best-fit delay {1e3 * d:.0f} ms, "
              f"residual {r:.4f} rad (at zero delay {r0:.4f} rad)")
    print("\n0.2 rad steps (roll, pitch), summary:")
    for name in ("roll", "pitch"):
        big = [f for _, s, f in step_sets[name] if abs(abs(s) - 0.2) < 0.05]
        if big:
            print(f"  {name}: {len(big)} steps; t10 {_rng([f['t10'] for f in big])} ms, "
                  f"t90 {_rng([f['t90'] for f in big])} ms, rise 10-90 {_rng([f['rise'] for f in big])} ms, "
                  f"overshoot {min(f['overshoot_pct'] for f in big):.1f} to "
                  f"{max(f['overshoot_pct'] for f in big):.1f} %, "
                  f"delay {_rng([f['delay'] for f in big])} ms, "
                  f"final/commanded {min(f['change'] / s for _, s, f in step_sets[name] if abs(abs(s) - 0.2) < 0.05):.2f}"
                  f"-{max(f['change'] / s for _, s, f in step_sets[name] if abs(abs(s) - 0.2) < 0.05):.2f}")

    # --- chirps
    print("\n## Chirps (0.08 rad, 0.2 -> 4 Hz over 25 s): ATTITUDE / target per 5 s window")
    print("(windows of 5 s of the sender's clock, i.e. 0.2-0.96, 0.96-1.72, ... Hz as sent; the "
          "band and f_c are in vehicle time, which ran slower than the host's at times)")
    print("axis   window_s  vehicle_s      band_Hz    f_c_Hz  amp_ratio  phase_deg  equiv_delay_ms")
    for axis, name in ((0, "roll"), (1, "pitch")):
        t0 = ph[f"{name}_chirp"][0]
        h0 = float(np.interp(t0, sp_t, sp_arr))
        spans = [tuple(np.interp([h0 + 5 * k, h0 + 5 * k + 5], sp_arr, sp_t)) for k in range(5)]
        for k, (flo, fhi, fc, amp, phd, dl) in enumerate(
                chirp_windows(sp_t, sp[:, axis], att_t, att[:, axis], spans)):
            a, b = spans[k]
            print(f"{name:6s} {5 * k:2d}-{5 * k + 5:2d}     {a:6.2f}-{b:6.2f}  {flo:4.2f}-{fhi:4.2f}  "
                  f"{fc:8.2f}  {amp:9.3f}  {phd:9.1f}  {dl:14.0f}")
        t1 = ph[f"{name}_chirp_settle"][0]
        d, r, r0 = best_delay(sp_t, sp[:, axis], att_t, att[:, axis], t0, t1)
        print(f"{name:6s} whole chirp: best-fit delay {1e3 * d:.0f} ms, residual {r:.4f} rad "
              f"(zero delay {r0:.4f})")

    # --- thrust steps: vertical response, for the record
    t0, t1 = ph["thrust_steps"][0], ph["thrust_steps_settle"][1]
    print(f"\n## Thrust steps {t0:.2f}-{t1:.2f} s: SET_ATTITUDE_TARGET thrust "
          f"{sp_thr[(sp_t >= t0) & (sp_t < t1)].min():.3f}-{sp_thr[(sp_t >= t0) & (sp_t < t1)].max():.3f}")

    # --- streams
    print("\n## Telemetry streams from PX4 (system %d): rate over the flight, arrival latency above "
          "the fastest ATTITUDE arrival (lower envelope of arrival - stamp, one point per %.0f ms)"
          % (sys_id, float(np.median(np.diff(clock.t_env)) * 1e3)))
    print("stream                  count   rate_Hz  median_dt_ms  p95_dt_ms  lat_p50_ms  lat_p95_ms  "
          "lat_max_ms")
    for mtype, stamp in (("ATTITUDE", "time_boot_ms"), ("ATTITUDE_QUATERNION", "time_boot_ms"),
                         ("LOCAL_POSITION_NED", "time_boot_ms"), ("ATTITUDE_TARGET", "time_boot_ms"),
                         ("HIL_STATE_QUATERNION", None), ("ACTUATOR_OUTPUT_STATUS", "time_usec"),
                         ("EXTENDED_SYS_STATE", None), ("HEARTBEAT", None)):
        rows = [(a, m) for a, s, m in recs.get(mtype, []) if s == sys_id]
        if not rows:
            continue
        arr = np.array([a for a, _ in rows])
        if stamp is not None:
            veh = np.array([getattr(m, stamp) for _, m in rows], dtype=float)
            veh /= 1000.0 if stamp == "time_boot_ms" else 1e6
            dts = np.diff(veh)
            span = veh[-1] - veh[0]
            lat = clock.latency_ms(arr, veh)
            lat_s = f"{np.percentile(lat, 50):10.2f}  {np.percentile(lat, 95):10.2f}  {lat.max():10.2f}"
        else:
            dts = np.diff(arr)
            span = arr[-1] - arr[0]
            lat_s = "         (no vehicle stamp)"
        print(f"{mtype:22s} {len(rows):6d}  {(len(rows) - 1) / span:8.1f}  {1e3 * np.median(dts):12.2f}  "
              f"{1e3 * np.percentile(dts, 95):9.2f}  {lat_s}")
    spl = clock.latency_ms(sp_arr, sp_t)
    print(f"SET_ATTITUDE_TARGET (sent) stamp vs send time: p50 {np.percentile(spl, 50):.2f} ms, "
          f"p95 {np.percentile(spl, 95):.2f} ms (the script stamped it from the last ATTITUDE + host time)")
    print(f"SET_ATTITUDE_TARGET sent: {len(sp_t)}, rate {(len(sp_t) - 1) / (sp_t[-1] - sp_t[0]):.1f} Hz")

    # setpoint round trip: a step sent -> the same step in ATTITUDE_TARGET
    at_arr, at_t, at_q = series(recs, "ATTITUDE_TARGET", sys_id, ["q[0]", "q[1]", "q[2]", "q[3]"])
    at = euler_from_q(at_q)
    rt_host, rt_veh = [], []
    for axis, name in ((0, "roll"), (1, "pitch")):
        for ts, s, _f in step_sets[name]:
            mid = 0.5 * s
            base = float(np.median(sp[(sp_t >= ts - 0.2) & (sp_t < ts), axis]))
            i_sp = np.nonzero((sp_t >= ts - 0.05) & ((sp[:, axis] - base) / s >= 0.5))[0]
            i_at = np.nonzero((at_t >= ts - 0.05) & ((at[:, axis] - base) / s >= 0.5))[0]
            if len(i_sp) and len(i_at) and abs(mid) > 0.02:
                rt_host.append(1e3 * (at_arr[i_at[0]] - sp_arr[i_sp[0]]))
                rt_veh.append(1e3 * (at_t[i_at[0]] - sp_t[i_sp[0]]))
    if rt_host:
        print(f"step sent -> seen in ATTITUDE_TARGET ({len(rt_host)} steps): host round trip "
              f"{_rng_ms(rt_host)} ms (median {np.median(rt_host):.1f}); vehicle stamps "
              f"{_rng_ms(rt_veh)} ms (median {np.median(rt_veh):.1f})")

    # --- estimator against SIH's truth
    hil = [(a, m) for a, s, m in recs["HIL_STATE_QUATERNION"] if s == sys_id]
    if not hil:
        print("\n(no HIL_STATE_QUATERNION: no truth to compare the estimate with)")
        return
    h_arr = np.array([a for a, _ in hil])
    h_e = unwrap_yaw(euler_from_q([m.attitude_quaternion for _, m in hil]))
    lat0, lon0, alt0 = hil[0][1].lat * 1e-7, hil[0][1].lon * 1e-7, hil[0][1].alt * 1e-3
    h_ned = np.array([[math.radians(m.lat * 1e-7 - lat0) * EARTH_R_M,
                       math.radians(m.lon * 1e-7 - lon0) * EARTH_R_M * math.cos(math.radians(lat0)),
                       -(m.alt * 1e-3 - alt0)] for _, m in hil])
    h_v = np.array([[m.vx, m.vy, m.vz] for _, m in hil], dtype=float) / 100.0
    airborne = (ph["climb"][0], ph["pitch_chirp_settle"][1] if math.isfinite(ph["pitch_chirp_settle"][1])
                else ph["pitch_chirp_settle"][0] + 2.0)
    a0, a1 = clock.arrival_of(airborne[0]), clock.arrival_of(airborne[1])
    print(f"\n## Estimator against SIH's truth (HIL_STATE_QUATERNION, on arrival times), airborne "
          f"{airborne[0]:.1f}-{airborne[1]:.1f} vehicle s")
    print("ATTITUDE vs truth: axis  lag_ms  std_at_lag_rad  std_at_0_rad  mean_rad   (lag > 0: estimate later)")
    for axis, name in ((0, "roll"), (1, "pitch"), (2, "yaw")):
        d, r, r0 = _lag(h_arr, h_e[:, axis], att_arr, att[:, axis], a0, a1)
        sel = (att_arr >= a0) & (att_arr <= a1)
        bias = float(np.mean(att[sel, axis] - np.interp(att_arr[sel], h_arr, h_e[:, axis])))
        print(f"                   {name:5s} {1e3 * d:6.0f}  {r:14.4f}  {r0:12.4f}  {bias:+9.4f}")
    print("ATTITUDE - truth per phase (mean / std, rad; yaw wrapped to +-pi):")
    truth = np.column_stack([np.interp(att_arr, h_arr, h_e[:, k]) for k in range(3)])
    diff = att - truth
    diff[:, 2] = (diff[:, 2] + math.pi) % (2 * math.pi) - math.pi
    for _, name, t0, t1 in phases:
        sel = (att_t >= t0) & (att_t < min(t1, airborne[1]))
        if sel.sum() < 10:
            continue
        mu, sd = diff[sel].mean(axis=0), diff[sel].std(axis=0)
        print(f"  {name:20s} roll {mu[0]:+.4f} / {sd[0]:.4f}   pitch {mu[1]:+.4f} / {sd[1]:.4f}   "
              f"yaw {mu[2]:+.4f} / {sd[2]:.4f}")
    lp_arr, lp_t, lp = series(recs, "LOCAL_POSITION_NED", sys_id, ["x", "y", "z", "vx", "vy", "vz"])
    sel = (lp_arr >= a0) & (lp_arr <= a1)
    print("LOCAL_POSITION_NED vs truth: axis  offset_m  std_m  range_m  above0.5Hz_m  vel_lag_ms  "
          "vel_std_m_s  vel_vs_own_pos_deriv_m_s")
    for k, name in enumerate("NED"):
        diff = lp[sel, k] - np.interp(lp_arr[sel], h_arr, h_ned[:, k])
        d, vr, _ = _lag(h_arr, h_v[:, k], lp_arr, lp[:, 3 + k], a0, a1)
        deriv = _smoothed_derivative(lp_t[sel], lp[sel, k], 0.5)
        own = float(np.sqrt(np.mean((lp[sel, 3 + k] - deriv) ** 2)))
        print(f"                             {name}     {np.mean(diff):+8.3f}  {np.std(diff):5.3f}  "
              f"{np.ptp(diff):7.3f}  {highpass_rms(lp_arr[sel], diff):12.4f}  {1e3 * d:10.0f}  "
              f"{vr:11.3f}  {own:24.3f}")


def _lag(t_ref, x_ref, t, x, a0, a1, lags=np.arange(-0.1, 0.3001, 0.002)):
    """Lag d minimising std(x(t) - x_ref(t - d)) over arrival times [a0, a1] (bias apart);
    (d, std at d, std at 0)."""
    return best_delay(t_ref, x_ref, t, x, a0, a1, delays_s=lags, demean=True)


def _smoothed_derivative(t, x, width_s):
    """Centred difference over +-width_s/2 (the README's 0.5 s smoothing)."""
    h = width_s / 2.0
    return (np.interp(t + h, t, x) - np.interp(t - h, t, x)) / (2 * h)


def _rng(xs):
    xs = [x for x in xs if x is not None]
    return f"{1e3 * min(xs):.0f}-{1e3 * max(xs):.0f}" if xs else "-"


def _rng_ms(xs):
    return f"{min(xs):.1f}-{max(xs):.1f}"


# ----------------------------------------------------------------------------- daemon flights

def daemon_report(folder: Path) -> None:
    from offboard.config import load_config
    from offboard.trajectory import make_trajectory, offset

    cfg = load_config(folder / "config.yaml")
    met = json.loads((folder / "metrics.json").read_text())
    recs = tlog_messages(folder / "flight.tlog", {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE",
                                                  "ATTITUDE_QUATERNION", "SET_ATTITUDE_TARGET"})
    sys_id = px4_sysid(recs)
    t0_tb = met["daemon"]["track_t0_time_boot_ms"] / 1000.0
    origin = met["daemon"]["takeoff_point_enu_m"]
    track_s = cfg.daemon.track_vehicle_s
    w0 = met.get("window_start_s", 2.0)
    ref = offset(make_trajectory(cfg.scenario.trajectory), origin, 0.0)
    _, lp_t, lp = series(recs, "LOCAL_POSITION_NED", sys_id, ["x", "y", "z"])
    t = lp_t - t0_tb
    sel = (t >= w0) & (t < track_s)
    tt = t[sel]
    pos_enu = np.column_stack([lp[sel, 1], lp[sel, 0], -lp[sel, 2]])
    ref_enu = np.array([ref(x).pos_enu_m for x in tt])
    e = pos_enu - ref_enu
    rms3 = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    rms_xyz = np.sqrt(np.mean(e * e, axis=0))
    mx = float(np.max(np.linalg.norm(e, axis=1)))
    print(f"\n# {folder.name}: PX4 system {sys_id}, trajectory {cfg.scenario.trajectory.name}, "
          f"tracking {w0:g}-{track_s:g} s after time_boot_ms {met['daemon']['track_t0_time_boot_ms']} "
          f"({sel.sum()} LOCAL_POSITION_NED samples)")
    print(f"position RMS 3-D {rms3:.3f} m (metrics.json {met['pos_rms_3d_m']:.3f}), max {mx:.3f} m "
          f"(metrics.json {met['pos_max_3d_m']:.3f}); E/N/U RMS "
          f"{rms_xyz[0]:.3f} / {rms_xyz[1]:.3f} / {rms_xyz[2]:.3f} m (metrics.json "
          + " / ".join(f"{x:.3f}" for x in met["pos_rms_xyz_m"]) + ")")
    for k, name in ((0, "east"), (1, "north")):
        f, frac = spectrum_peak(tt, e[:, k])
        f_all, _ = spectrum_peak(tt, e[:, k], f_min=0.0)
        print(f"  {name:5s} error spectrum: peak above 0.5 Hz at {f:.2f} Hz, {100 * frac:.0f} % of the "
              f"power above 0.5 Hz (overall peak {f_all:.2f} Hz)")
    # attitude against the daemon's attitude target over the same window
    if sum(src == sys_id for _, src, _ in recs["ATTITUDE"]) > 0.5 * len(recs["ATTITUDE_QUATERNION"]):
        _, at_t, atq = series(recs, "ATTITUDE", sys_id, ["roll", "pitch", "yaw"])
    else:   # the daemon asks PX4 for ATTITUDE_QUATERNION
        _, at_t, aq = series(recs, "ATTITUDE_QUATERNION", sys_id, ["q1", "q2", "q3", "q4"])
        atq = euler_from_q(aq)
    sp_rows = [(a, m) for a, s, m in recs["SET_ATTITUDE_TARGET"] if m.target_system == sys_id]
    sp_t = np.array([m.time_boot_ms for _, m in sp_rows], dtype=float) / 1000.0
    sp = euler_from_q([m.q for _, m in sp_rows])
    ta = at_t - t0_tb
    asel = (ta >= w0) & (ta < track_s)
    att_rms = [float(np.sqrt(np.mean((atq[asel, k] - np.interp(at_t[asel], sp_t, sp[:, k])) ** 2)))
               for k in (0, 1)]
    tilt = np.arccos(np.clip(np.cos(atq[asel, 0]) * np.cos(atq[asel, 1]), -1, 1))
    print(f"  attitude vs target RMS roll/pitch {att_rms[0]:.3f} / {att_rms[1]:.3f} rad "
          f"(metrics.json att_rms_rad {met['att_rms_rad'][0]:.3f} / {met['att_rms_rad'][1]:.3f}); "
          f"tilt max {tilt.max():.3f} rad (metrics.json {met['tilt_max_rad']:.3f})")
    for axis, name in ((0, "roll"), (1, "pitch")):
        d, r, r0 = best_delay(sp_t, sp[:, axis], at_t, atq[:, axis], t0_tb + w0, t0_tb + track_s)
        print(f"  {name:5s} best-fit delay of ATTITUDE behind the daemon's target {1e3 * d:.0f} ms "
              f"(residual {r:.3f} rad, at zero delay {r0:.3f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sysid", type=Path, default=DATA / "sysid_attitude_offboard.tlog",
                    help="the identification flight's tlog (default: %(default)s)")
    ap.add_argument("--no-sysid", action="store_true", help="skip the identification flight")
    ap.add_argument("--daemon", type=Path, action="append", default=[],
                    help="a daemon flight folder (flight.tlog, config.yaml, metrics.json); repeatable")
    args = ap.parse_args(argv)
    if not args.no_sysid:
        if not args.sysid.is_file():
            print(f"no such tlog: {args.sysid}", file=sys.stderr)
            return 2
        sysid_report(args.sysid)
    for d in args.daemon:
        for name in ("flight.tlog", "config.yaml", "metrics.json"):
            if not (d / name).is_file():
                print(f"{d}: missing {name}", file=sys.stderr)
                return 2
        daemon_report(d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
