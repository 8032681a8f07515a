"""How well PX4's inner loop as simulated here fits a genuine PX4 (``offboard bench px4-fit``,
``offboard fit-inner-loop --tlog FILE``; issue 14).

The recorded SET_ATTITUDE_TARGET stream of an identification flight (OFFBOARD attitude mode,
phases marked by NAMED_VALUE_INT 'phase', as ../shared/data/px4-sih/README.md describes) is
replayed, in the vehicle's time, into :mod:`offboard.control.px4_inner` (PX4's attitude and
rate controllers, gyro filters, allocation, SIH's motors) driving the project's plant
(plant_sitl.dynamics, paper model) with the vehicle's facts (SIH_MASS, SIH_I*, SIH_KDV,
SIH_KDW). Each excited phase (roll steps, pitch steps, roll chirp, pitch chirp, with its
settle) starts from PX4's recorded state (ATTITUDE and its rates, LOCAL_POSITION_NED's
velocity). The simulated attitude is compared with PX4's ATTITUDE (its estimate, which its
controller acts on) with the issue's figures: RMS difference over the phase; per 0.2 rad
step the 10-90 % rise time (from the target's step to 10 % / 90 % of the step) and the
overshoot; per 5 s window of the chirps the amplitude ratio against the target.

The figures' definitions (find_steps, step_figures, chirp_windows, best_delay, spectrum_peak) are those of
scripts/px4_sysid_figures.py (h6), copied here so the package does not import a script.
"""

from __future__ import annotations

NAME = "px4-fit"
HELP = "PX4 inner-loop fit: replay a PX4 identification tlog into the simulated PX4 inner loop"

import csv
import math
from pathlib import Path

import numpy as np

PHASES = {1: "climb", 2: "hover", 3: "roll_steps", 4: "roll_steps_settle", 5: "pitch_steps",
          6: "pitch_steps_settle", 7: "yaw_steps", 8: "yaw_steps_settle", 9: "thrust_steps",
          10: "thrust_steps_settle", 11: "roll_chirp", 12: "roll_chirp_settle", 13: "pitch_chirp",
          14: "pitch_chirp_settle"}
# (phase, its settle, axis 0 roll / 1 pitch, kind)
FIT_PHASES = (("roll_steps", "roll_steps_settle", 0, "steps"),
              ("pitch_steps", "pitch_steps_settle", 1, "steps"),
              ("roll_chirp", "roll_chirp_settle", 0, "chirp"),
              ("pitch_chirp", "pitch_chirp_settle", 1, "chirp"))
# the bars
BAR_RMS_RAD = 0.03
BAR_RISE_REL = 0.20
BAR_OVERSHOOT_PP = 5.0
BAR_AMP_REL = 0.20
STEP_HOLD_S = 1.2
SETTLE_S = 2.0          # each phase's settle (the last one ends with the landing)
PLANT_SUBSTEPS = 4
DEFAULT_TLOG = Path("/work/shared/data/px4-sih/sysid_attitude_offboard.tlog")
BUNDLED = Path(__file__).resolve().parents[2] / "tests" / "data" / "px4_sih_sysid_streams.npz"


# ----------------------------------------------------------------------------- data

def read_params_file(path) -> dict[str, float]:
    """A PX4 parameter file: CSV with name,value columns (as MAVLink read back), or QGC's
    .params (tab-separated: vehicle, component, name, value, type)."""
    text = Path(path).read_text()
    out = {}
    if text.lstrip().startswith("name,"):
        for r in csv.DictReader(text.splitlines()):
            out[r["name"]] = float(r["value"])
        return out
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        name, value = ((parts[2], parts[3]) if len(parts) >= 4 else
                       (parts[0], parts[1]) if len(parts) == 2 else (None, None))
        try:
            out[name] = float(value)
        except (TypeError, ValueError):
            continue
    if not out:
        raise ValueError(f"{path}: no parameters found (expected name,value CSV or QGC .params)")
    return out


def tlog_messages(path, types) -> dict[str, list]:
    """{type: [(arrival_s, src_system, msg), ...]} of the listed message types in a tlog
    (pymavlink, common dialect, robust parsing), in the order recorded."""
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    out: dict[str, list] = {t: [] for t in types}
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        t = msg.get_type()
        if t in out:
            out[t].append((msg._timestamp, msg.get_srcSystem(), msg))
    return out


def read_tlog(path) -> dict:
    """The streams the fit needs, from a tlog (pymavlink): vehicle-time arrays, radians, NED/FRD.
    PARAM_VALUEs the vehicle sent, if any, come back as ``params``."""
    from pymavlink import mavutil
    rec = tlog_messages(path, ("HEARTBEAT", "ATTITUDE", "SET_ATTITUDE_TARGET", "LOCAL_POSITION_NED",
                               "NAMED_VALUE_INT", "PARAM_VALUE"))
    px4 = [s for _, s, h in rec["HEARTBEAT"] if h.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4]
    if not px4:
        raise ValueError(f"{path}: no PX4 HEARTBEAT (autopilot 12)")
    sid = px4[0]
    att = [msg for _, s, msg in rec["ATTITUDE"] if s == sid]
    sp = [msg for _, _, msg in rec["SET_ATTITUDE_TARGET"] if msg.target_system == sid]
    lp = [msg for _, s, msg in rec["LOCAL_POSITION_NED"] if s == sid]
    marks = [(msg.time_boot_ms / 1000.0, msg.value) for _, _, msg in rec["NAMED_VALUE_INT"]
             if msg.name.rstrip("\x00") == "phase"]
    if not att or not sp or not marks:
        raise ValueError(f"{path}: needs ATTITUDE, SET_ATTITUDE_TARGET and NAMED_VALUE_INT "
                         f"'phase' marks (found {len(att)}, {len(sp)}, {len(marks)})")
    params = {msg.param_id.rstrip("\x00"): float(msg.param_value)
              for _, s, msg in rec["PARAM_VALUE"] if s == sid}
    return {
        "att_t": np.array([a.time_boot_ms for a in att], dtype=float) / 1000.0,
        "att": np.array([[a.roll, a.pitch, a.yaw, a.rollspeed, a.pitchspeed, a.yawspeed]
                         for a in att], dtype=float),
        "sp_t": np.array([a.time_boot_ms for a in sp], dtype=float) / 1000.0,
        "sp_q": np.array([a.q for a in sp], dtype=float),
        "sp_thrust": np.array([a.thrust for a in sp], dtype=float),
        "lp_t": np.array([a.time_boot_ms for a in lp], dtype=float) / 1000.0,
        "lp_v": np.array([[a.vx, a.vy, a.vz] for a in lp], dtype=float),
        "marks": np.array(sorted(marks), dtype=float),
        "params": params,
    }


def read_npz(path) -> dict:
    z = np.load(path)
    d = {k: z[k].astype(float) for k in ("att_t", "att", "sp_t", "sp_q", "sp_thrust", "lp_t",
                                         "lp_v", "marks")}
    d["params"] = {}
    return d


def load(path) -> dict:
    return read_npz(path) if str(path).endswith(".npz") else read_tlog(path)


def phase_windows(marks):
    """{name: (start_s, end_s)} in vehicle time from the (time, id) phase marks."""
    marks = sorted((float(t), int(v)) for t, v in marks)
    out = {}
    for i, (t, pid) in enumerate(marks):
        end = marks[i + 1][0] if i + 1 < len(marks) else math.inf
        out[PHASES.get(pid, str(pid))] = (t, end)
    return out


def euler_ned_from_q(q) -> np.ndarray:
    """(N, 4) w, x, y, z -> (N, 3) roll, pitch, yaw (ZYX)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.column_stack([np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                            np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)),
                            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))])


# ----------------------------------------------------------------------------- figures
# (scripts/px4_sysid_figures.py)

def best_delay(tu, u, ty, y, t0, t1, delays_s=np.arange(0.0, 0.5001, 0.002)):
    sel = (ty >= t0) & (ty <= t1)
    tt, yy = ty[sel], y[sel]
    rms = np.array([np.sqrt(np.mean((yy - np.interp(tt - d, tu, u)) ** 2)) for d in delays_s])
    k = int(np.argmin(rms))
    return float(delays_s[k]), float(rms[k])


def find_steps(tu, u, t0, t1, min_jump=0.03):
    """Step instants of the target u within [t0, t1): (t_step, level_before, level_after)."""
    sel = np.nonzero((tu >= t0) & (tu < t1))[0]
    jumps = [i for i in sel[1:] if abs(u[i] - u[i - 1]) > min_jump]
    steps, last = [], -math.inf
    for i in jumps:
        if tu[i] - last < 0.3:
            continue
        last = tu[i]
        before = np.median(u[(tu >= tu[i] - 0.2) & (tu < tu[i])])
        after = np.median(u[(tu >= tu[i]) & (tu < tu[i] + 0.1)])
        steps.append((float(tu[i]), float(before), float(after)))
    return steps


def _first_cross(t, frac, level):
    k = np.nonzero(frac >= level)[0]
    if len(k) == 0:
        return None
    i = k[0]
    if i == 0:
        return float(t[0])
    f0, f1 = frac[i - 1], frac[i]
    return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))


def target_change(tu, u, t_step, hold_s=STEP_HOLD_S):
    """The change the target asks by the end of a step's hold: its mean over the hold's last
    0.35 s minus its level before the step. The sender's hold law keeps moving the target
    after the jump (README of the recording), so this is 0.7-1.05 of the jump."""
    before = float(np.mean(u[(tu >= t_step - 0.1) & (tu < t_step)]))
    end = (tu >= t_step + hold_s - 0.35) & (tu < t_step + hold_s - 0.02)
    return float(np.mean(u[end])) - before


def step_figures(ty, y, t_step, step, hold_s=STEP_HOLD_S):
    """Against the change ``step`` at t_step: t10, t90 (from the step to 10 % / 90 % of it on
    y), the 10-90 % rise and the overshoot (peak beyond the change, %)."""
    base = float(np.mean(y[(ty >= t_step - 0.1) & (ty < t_step)]))
    win = (ty >= t_step) & (ty < t_step + hold_s - 0.02)
    tt, frac = ty[win] - t_step, (y[win] - base) / step
    t10 = _first_cross(tt, frac, 0.1)
    t90 = _first_cross(tt, frac, 0.9)
    return dict(t10=t10, t90=t90,
                rise=(t90 - t10) if t10 is not None and t90 is not None else None,
                overshoot_pct=100.0 * (float(np.max(frac)) - 1.0))


def _detrend(x):
    t = np.arange(len(x))
    return x - np.polyval(np.polyfit(t, x, 1), t)


def chirp_transfer(tu, u, ty, y, a, b, fs=200.0):
    """y against u over [a, b): (the excited band's frequencies (bins above 10 % of the
    window's peak target power), the transfer H over that band, its power-weighted centre)."""
    tg = np.arange(a, b, 1.0 / fs)
    uu = _detrend(np.interp(tg, tu, u))
    yy = _detrend(np.interp(tg, ty, y))
    w = np.hanning(len(tg))
    U, Y = np.fft.rfft(uu * w), np.fft.rfft(yy * w)
    f = np.fft.rfftfreq(len(tg), 1.0 / fs)
    p = np.abs(U) ** 2
    band = (p > 0.1 * p.max()) & (f > 0.05)
    H = np.sum(Y[band] * np.conj(U[band])) / np.sum(p[band])
    return f[band], H, float(np.sum(f[band] * p[band]) / np.sum(p[band]))


def chirp_windows(tu, u, ty, y, spans, fs=200.0):
    """Per (a, b) span: (f_centre_hz, amplitude ratio, phase_deg) of y against u over the
    window's excited band (chirp_transfer)."""
    rows = []
    for a, b in spans:
        _, H, fc = chirp_transfer(tu, u, ty, y, a, b, fs)
        rows.append((fc, float(abs(H)), math.degrees(math.atan2(H.imag, H.real))))
    return rows


def spectrum_peak(t, x, f_min=0.5, fs=50.0):
    """(peak frequency above f_min, fraction of the power above f_min) of x's periodogram
    (mean removed, Hann window): the limit-cycle figure of a position error."""
    tg = np.arange(t[0], t[-1], 1.0 / fs)
    xg = np.interp(tg, t, x)
    xg = xg - xg.mean()
    X = np.fft.rfft(xg * np.hanning(len(xg)))
    f = np.fft.rfftfreq(len(xg), 1.0 / fs)
    p = np.abs(X) ** 2
    hi = f >= f_min
    k = np.argmax(np.where(hi, p, -1.0))
    return float(f[k]), float(p[hi].sum() / p[f > 0].sum())


def chirp_spans(t0, t1, n=5):
    """The chirp's 5 s windows (the sender's windows; in vehicle time, the phase split evenly
    up to its settle)."""
    w = (t1 - t0) / n
    return [(t0 + k * w, t0 + (k + 1) * w) for k in range(n)]


# ----------------------------------------------------------------------------- replay

def simulate_phase(d: dict, params: dict, t0: float, t1: float, angular_drag: str = "linear"):
    """Fly PX4's inner loop + the plant over [t0, t1] on the recorded target; returns
    (t, euler NED (N, 3)). ``angular_drag``: 'linear' (SIH: -SIH_KDW w) or 'quadratic' (the
    paper model's k |w| w with k = SIH_KDW)."""
    from offboard.control.px4_inner import (SIH_QUADX_DEFAULTS, px4_inner_gains, px4_inner_initial,
                                            px4_inner_step, quat_from_euler, loop_rate_hz,
                                            px4_attitude_rates)
    from offboard.frames import paper_euler_from_q_ned_frd
    from plant_sitl.dynamics import PlantParams, plant_constants, rk4_step

    p = {**SIH_QUADX_DEFAULTS, **params}       # the SIH facts; missing: the SIH defaults
    g = px4_inner_gains(p)
    dt = 1.0 / loop_rate_hz(p)
    h = dt / PLANT_SUBSTEPS
    kdw = p["SIH_KDW"]
    quad = angular_drag == "quadratic"
    P = PlantParams(mass_kg=p["SIH_MASS"], gravity_m_s2=9.80665,
                    drag_lin_over_m=(p["SIH_KDV"] / p["SIH_MASS"],) * 3,
                    inertia_kg_m2=(p["SIH_IXX"], p["SIH_IYY"], p["SIH_IZZ"]),
                    rotor_inertia_kg_m2=0.0, drag_ang=(kdw,) * 3 if quad else (0.0,) * 3,
                    thrust_coeff=1.0, torque_coeff=p["SIH_Q_MAX"] / p["SIH_T_MAX"],
                    arm_length_m=p["SIH_L_ROLL"], rotor_thrust_min_n=0.0,
                    rotor_thrust_max_n=p["SIH_T_MAX"])
    c = plant_constants(P)
    inv_j = (1.0 / P.inertia_kg_m2[0], 1.0 / P.inertia_kg_m2[1], 1.0 / P.inertia_kg_m2[2])
    att_t, att = d["att_t"], d["att"]
    i0 = int(np.searchsorted(att_t, t0))
    j0 = min(int(np.searchsorted(d["lp_t"], t0)), len(d["lp_t"]) - 1)
    r, pt, y, wp, wq, wr = att[i0]
    vn, ve, vd = d["lp_v"][j0]
    # paper frame: roll, -pitch, pi/2 - yaw; FLU rates p, -q, -r; ENU velocity
    x = (0.0, 0.0, 10.0, ve, vn, -vd, r, -pt, math.pi / 2 - y, wp, -wq, -wr)
    sp_t, sp_q, sp_thr = d["sp_t"], d["sp_q"], d["sp_thrust"]
    k = max(int(np.searchsorted(sp_t, t0, side="right")) - 1, 0)
    qd = quat_from_euler(*paper_euler_from_q_ned_frd(tuple(sp_q[k])))
    q = quat_from_euler(*x[6:9])
    s = px4_inner_initial(g, x[9:12], float(sp_thr[k]),
                          px4_attitude_rates(g, q, qd, math.nan))
    n = int(math.ceil((t1 - t0) / dt))
    ts = t0 + dt * np.arange(1, n + 1)
    out = np.empty((n, 3))
    d0 = (0.0,) * 6
    nan = math.nan
    t = t0
    for i in range(n):
        while k + 1 < len(sp_t) and sp_t[k + 1] <= t:
            k += 1
            qd = quat_from_euler(*paper_euler_from_q_ned_frd(tuple(sp_q[k])))
        q = quat_from_euler(x[6], x[7], x[8])
        s, (ut, mx, my, mz), _, _ = px4_inner_step(g, s, q, x[9:12], qd, float(sp_thr[k]),
                                                   nan, dt, False)
        u = (ut, mx, my, mz, 0.0)
        for _ in range(PLANT_SUBSTEPS):
            # linear: SIH's angular damper -KDW w, as an angular acceleration
            dist = d0 if quad else (0.0, 0.0, 0.0, -kdw * x[9] * inv_j[0], -kdw * x[10] * inv_j[1],
                                    -kdw * x[11] * inv_j[2])
            x = rk4_step(c, h, x, u, dist)
        t = t0 + dt * (i + 1)
        out[i] = (x[6], -x[7], math.pi / 2 - x[8])
    return ts, out


def fit(d: dict, params: dict | None = None, angular_drag: str = "linear") -> dict:
    """Every figure of the fit (PX4 and simulated) and whether each bar is met."""
    params = {**(d.get("params") or {}), **(params or {})}
    ph = phase_windows(d["marks"])
    sp_e = euler_ned_from_q(d["sp_q"])
    res = {"phases": {}, "traces": {}}
    for start, settle, axis, kind in FIT_PHASES:
        if start not in ph or settle not in ph:
            continue
        t0, t1 = ph[start][0], min(ph[settle][1], ph[settle][0] + SETTLE_S)
        ts, e = simulate_phase(d, params, t0, t1, angular_drag)
        at, ay = d["att_t"], d["att"][:, axis]
        sel = (at >= t0) & (at < t1)
        sim_i = np.interp(at[sel], ts, e[:, axis])
        rms = float(np.sqrt(np.mean((sim_i - ay[sel]) ** 2)))
        row = {"t0": t0, "t1": t1, "axis": axis, "kind": kind, "rms_rad": rms,
               "rms_ok": rms <= BAR_RMS_RAD,
               "delay_px4_s": best_delay(d["sp_t"], sp_e[:, axis], at, ay, t0, t1)[0],
               "delay_sim_s": best_delay(d["sp_t"], sp_e[:, axis], ts, e[:, axis], t0, t1)[0]}
        if kind == "steps":
            steps = []
            for t_s, before, after in find_steps(d["sp_t"], sp_e[:, axis], t0, t1):
                st = after - before
                if abs(abs(st) - 0.2) >= 0.05:
                    continue
                ch = target_change(d["sp_t"], sp_e[:, axis], t_s)
                a = step_figures(at, ay, t_s, ch)
                b = step_figures(ts, e[:, axis], t_s, ch)
                ok_r = (a["rise"] is not None and b["rise"] is not None
                        and abs(b["rise"] / a["rise"] - 1.0) <= BAR_RISE_REL)
                ok_o = abs(b["overshoot_pct"] - a["overshoot_pct"]) <= BAR_OVERSHOOT_PP
                steps.append({"t_step": t_s, "step_rad": st, "change_rad": ch, "px4": a, "sim": b,
                              "rise_ok": ok_r, "overshoot_ok": ok_o})
            row["steps"] = steps
        else:
            spans = chirp_spans(t0, ph[settle][0])
            a = chirp_windows(d["sp_t"], sp_e[:, axis], at, ay, spans)
            b = chirp_windows(d["sp_t"], sp_e[:, axis], ts, e[:, axis], spans)
            row["windows"] = [{"f_hz": pa[0], "amp_px4": pa[1], "amp_sim": pb[1],
                               "phase_px4_deg": pa[2], "phase_sim_deg": pb[2],
                               "amp_ok": abs(pb[1] / pa[1] - 1.0) <= BAR_AMP_REL}
                              for pa, pb in zip(a, b)]
        res["phases"][start] = row
        res["traces"][start] = (ts, e[:, axis], at[sel], ay[sel], d["sp_t"], sp_e[:, axis])
    oks = []
    for row in res["phases"].values():
        oks.append(row["rms_ok"])
        for s in row.get("steps", []):
            oks += [s["rise_ok"], s["overshoot_ok"]]
        for w in row.get("windows", []):
            oks.append(w["amp_ok"])
    res["all_ok"] = bool(oks) and all(oks)
    return res


def _ms(x):
    return "-" if x is None else f"{1e3 * x:.0f}"


def report(res: dict) -> str:
    L = []
    for name, row in res["phases"].items():
        L.append(f"{name:12s} {row['t0']:7.2f}-{row['t1']:7.2f} s  RMS(sim - PX4 ATTITUDE) "
                 f"{row['rms_rad']:.4f} rad (bar {BAR_RMS_RAD}) {'ok' if row['rms_ok'] else 'MISS'}"
                 f";  best-fit delay behind the target: PX4 {1e3 * row['delay_px4_s']:.0f} ms, "
                 f"sim {1e3 * row['delay_sim_s']:.0f} ms")
        for s in row.get("steps", []):
            a, b = s["px4"], s["sim"]
            L.append(f"    step {s['step_rad']:+.3f} rad (target change {s['change_rad']:+.3f}) at "
                     f"{s['t_step']:.2f} s: rise 10-90 "
                     f"PX4 {_ms(a['rise'])} ms, sim {_ms(b['rise'])} ms "
                     f"({'ok' if s['rise_ok'] else 'MISS'}); overshoot PX4 "
                     f"{a['overshoot_pct']:.1f} %, sim {b['overshoot_pct']:.1f} % "
                     f"({'ok' if s['overshoot_ok'] else 'MISS'}); t10 {_ms(a['t10'])}/{_ms(b['t10'])}"
                     f" ms, t90 {_ms(a['t90'])}/{_ms(b['t90'])} ms")
        for w in row.get("windows", []):
            L.append(f"    window f_c {w['f_hz']:.2f} Hz: amplitude ratio PX4 {w['amp_px4']:.3f},"
                     f" sim {w['amp_sim']:.3f} ({100 * (w['amp_sim'] / w['amp_px4'] - 1):+.0f} %,"
                     f" {'ok' if w['amp_ok'] else 'MISS'}); phase PX4 {w['phase_px4_deg']:.0f},"
                     f" sim {w['phase_sim_deg']:.0f} deg")
    L.append("all bars met" if res["all_ok"] else "bars missed: see MISS above")
    return "\n".join(L)


def plot(res: dict, path) -> None:
    from offboard.plots import _plt
    plt = _plt()
    names = list(res["traces"])
    fig, axes = plt.subplots(len(names), 1, figsize=(11, 2.6 * len(names)))
    for ax, name in zip(np.atleast_1d(axes), names):
        ts, ys, at, ay, spt, spy = res["traces"][name]
        t0, t1 = res["phases"][name]["t0"], res["phases"][name]["t1"]
        m = (spt >= t0) & (spt < t1)
        ax.plot(spt[m], spy[m], color="0.6", lw=0.8, label="target (SET_ATTITUDE_TARGET)")
        ax.plot(at, ay, lw=1.0, label="PX4 ATTITUDE")
        ax.plot(ts, ys, lw=1.0, ls="--", label="simulated PX4 inner loop")
        ax.set_title(f"{name}: RMS {res['phases'][name]['rms_rad']:.4f} rad")
        ax.set_ylabel("rad")
        ax.legend(loc="upper right", fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("vehicle time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(p) -> None:
    p.add_argument("--tlog", default=None,
                   help="identification tlog (default: the genuine PX4 SIH recording if present, "
                        "else the bundled extract tests/data/px4_sih_sysid_streams.npz)")
    p.add_argument("--params", default=None,
                   help="PX4 parameter file (name,value CSV or QGC .params); default: the "
                        "tlog's PARAM_VALUEs over the SIH quadrotor's defaults")
    p.add_argument("--angular-drag", choices=("linear", "quadratic"), default="linear")
    p.add_argument("--plot", default=None, help="write a figure of PX4's and the SITL's response")


def run(args) -> int:
    import sys
    path = args.tlog or (DEFAULT_TLOG if DEFAULT_TLOG.is_file() else BUNDLED)
    try:
        d = load(path)
        params = read_params_file(args.params) if args.params else {}
    except (OSError, ValueError, KeyError) as exc:
        print(f"px4 inner-loop fit: {exc}", file=sys.stderr)
        return 2
    if not any(name in phase_windows(d["marks"]) for name, *_ in FIT_PHASES):
        print(f"px4 inner-loop fit: {path}: no roll/pitch step or chirp phase marked "
              f"(NAMED_VALUE_INT 'phase' ids 3, 5, 11, 13)", file=sys.stderr)
        return 2
    res = fit(d, params, args.angular_drag)
    print(f"# {Path(path).name}: PX4 inner loop (offboard/control/px4_inner.py) + plant, "
          f"against PX4's ATTITUDE")
    print(report(res))
    if args.plot:
        plot(res, args.plot)
        print(f"figure: {args.plot}")
    return 0 if res["all_ok"] else 1
