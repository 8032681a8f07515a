#!/usr/bin/env python3
"""Replay the genuine PX4 SIH identification flight's SET_ATTITUDE_TARGET stream into this
project's PX4-style cascade (offboard/control/px4_cascade.py, ``Px4AttitudeRateControl``)
driving the project's plant (plant_sitl/dynamics.py) with configs/px4-sih.yaml's vehicle
facts, and print the identification figures of scripts/px4_sysid_figures.py beside PX4's
(issue 14, item 1: "measure it against PX4 first").

Each excited phase (roll steps, pitch steps, roll chirp, pitch chirp, each with its settle) is
flown separately from PX4's recorded state at the phase start (ATTITUDE, its body rates,
LOCAL_POSITION_NED's velocity); the target is the recorded stream in vehicle time (its
attitude quaternion; thrust = normalised thrust x 4 SIH_T_MAX, PX4's fill_thrust and
allocation for this airframe); body rates are ignored as PX4 ignored them (type_mask 7).

Variants (``--variant``, repeatable; each is the project's cascade with something around it
changed, to attribute the gap to PX4's structure; docs/px4-inner-loop.md gives the facts):

    project     the cascade as configured (configs/px4-sih.yaml baselines.px4_cascade,
                i.e. the project's defaults, MC_ROLL_P 6.5), at attitude_controller.rate_hz
    px4params   the same with PX4 SIH's recorded parameters (MC_*_P, MC_*RATE_*, limits)
    +torque     ... and PX4's allocation scale: a normalised torque of 1 is 2 sqrt(2) x
                SIH_L_ROLL x SIH_T_MAX = 2.83 N m on roll/pitch, 4 SIH_Q_MAX = 0.4 N m on yaw
                (the cascade maps 1 to arm x rotor max = 1.0 / 0.2 N m)
    +motor      ... and SIH's first-order motor lag, SIH_T_TAU = 50 ms, per rotor
    +250hz      ... and PX4 SIH's loop rate, 250 Hz (the vehicle clock ticks in 4 ms)
    +gyro       ... and the 40 Hz (IMU_GYRO_CUTOFF) 2nd-order Butterworth on the rates the
                rate loop sees, D on the derivative of the filtered rate low-passed at 20 Hz
                (IMU_DGYRO_CUTOFF)

    python scripts/px4_cascade_replay.py [--variant project --variant px4params ...]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import px4_sysid_figures as fig  # noqa: E402  (the same figures, one definition)

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("project", "px4params", "+torque", "+motor", "+250hz", "+gyro")
PHASES = (("roll_steps", "roll_steps_settle", 0, "steps"),
          ("pitch_steps", "pitch_steps_settle", 1, "steps"),
          ("roll_chirp", "roll_chirp_settle", 0, "chirp"),
          ("pitch_chirp", "pitch_chirp_settle", 1, "chirp"))
PX4_NAMES = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_ROLLRATE_P", "MC_ROLLRATE_I",
             "MC_ROLLRATE_D", "MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D",
             "MC_YAWRATE_P", "MC_YAWRATE_I", "MC_YAWRATE_D", "MC_RR_INT_LIM", "MC_PR_INT_LIM",
             "MC_YR_INT_LIM", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")


def read_params(path: Path) -> dict[str, float]:
    with open(path) as f:
        return {r["name"]: float(r["value"]) for r in csv.DictReader(f)}


class Butter2:
    """2nd-order Butterworth low-pass (bilinear), per axis; PX4's LowPassFilter2p shape."""

    def __init__(self, fs: float, fc: float, n: int = 3):
        fr = fs / fc
        ohm = math.tan(math.pi / fr)
        c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
        self.b0 = ohm * ohm / c
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (ohm * ohm - 1.0) / c
        self.a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
        self.d1 = [0.0] * n
        self.d2 = [0.0] * n

    def reset(self, x):
        # steady state at x
        for i, xi in enumerate(x):
            d = xi / (self.b0 + self.b1 + self.b2)
            self.d1[i] = d
            self.d2[i] = d

    def apply(self, x):
        out = []
        for i, xi in enumerate(x):
            d0 = xi - self.d1[i] * self.a1 - self.d2[i] * self.a2
            y = d0 * self.b0 + self.d1[i] * self.b1 + self.d2[i] * self.b2
            self.d2[i] = self.d1[i]
            self.d1[i] = d0
            out.append(y)
        return out


class _Belief:
    """The airframe the cascade believes, with one field replaced (the torque scale)."""

    def __init__(self, base, **over):
        self._base, self._over = base, over

    def __getattr__(self, k):
        return self._over[k] if k in self._over else getattr(self._base, k)


def simulate(variant_set: set[str], cfg, params, sp_t, sp_q, sp_thr, t0, t1, x0_ned):
    """Fly the cascade + plant from t0 to t1 on the target stream; returns (t, euler NED/FRD)."""
    from offboard.control.px4_cascade import Px4AttitudeRateControl
    from offboard.control.types import AttitudeMeas, AttitudeThrustCmd
    from offboard.frames import paper_euler_from_q_ned_frd, q_ned_frd_from_paper_euler
    from plant_sitl.dynamics import Rk4Plant, mix, plant_params

    veh = cfg.vehicle
    pc = cfg.baselines.px4_cascade
    if "px4params" in variant_set:
        pc = dataclasses.replace(pc, **{k: params[k] for k in PX4_NAMES})
    belief = veh
    if "+torque" in variant_set:
        # tau_max = arm x rotor max in the cascade; PX4's normalised mix gives 2 sqrt(2) L T_MAX
        # on roll/pitch and 4 Q_MAX on yaw: scale the believed arm and torque coefficient
        belief = _Belief(veh, arm_length_m=2.0 * math.sqrt(2.0) * params["SIH_L_ROLL"],
                         torque_coeff=4.0 * params["SIH_Q_MAX"] / (2.0 * params["SIH_T_MAX"])
                         * veh.thrust_coeff)
    law = Px4AttitudeRateControl(pc, belief)
    P = plant_params(cfg.plant)
    rate_hz = 250.0 if "+250hz" in variant_set else float(cfg.attitude_controller.rate_hz)
    dt = 1.0 / rate_hz
    sub = max(1, int(round(dt / 0.002)))           # plant RK4 steps of <= 2 ms
    plant = Rk4Plant(P, dt / sub)
    tau_m = params["SIH_T_TAU"] if "+motor" in variant_set else 0.0
    gyro = "+gyro" in variant_set
    full_n = 4.0 * params["SIH_T_MAX"]

    # initial state, paper frame (ENU, FLU): PX4's recorded attitude, rates, velocity
    roll, pitch, yaw, p, q, r, vn, ve, vd = x0_ned
    qn = _quat_from_euler_ned(roll, pitch, yaw)
    ph, th, ps = paper_euler_from_q_ned_frd(qn)
    x = (0.0, 0.0, 3.0, ve, vn, -vd, ph, th, ps, p, -q, -r)
    state = law.initial_state()
    lp = Butter2(rate_hz, params["IMU_GYRO_CUTOFF"]) if gyro else None
    lpd = Butter2(rate_hz, params["IMU_DGYRO_CUTOFF"]) if gyro else None
    if gyro:
        lp.reset(x[9:12])
        lpd.reset((0.0, 0.0, 0.0))
    rotors = None
    prev_f = None
    ts, out = [], []
    t = t0
    k = np.searchsorted(sp_t, t0)
    keep_every = max(1, int(round(rate_hz / 250.0)))    # output at 250 Hz (ATTITUDE: ~200 Hz)
    n_step, k_cmd, cmd = 0, -1, None
    while t < t1:
        while k + 1 < len(sp_t) and sp_t[k + 1] <= t:
            k += 1
        if k != k_cmd:
            cr, cp, cy = paper_euler_from_q_ned_frd(tuple(sp_q[k]))
            cmd = AttitudeThrustCmd(cr, cp, cy, sp_thr[k] * full_n, 0.0)
            k_cmd = k
        rates = x[9:12]
        if gyro:
            # the law differentiates the rates it is given; feed it the filtered rate and
            # correct its D term to act on the 20 Hz low-passed derivative of that rate
            f = lp.apply(rates)
            deriv = [(a - b) / dt for a, b in zip(f, prev_f)] if prev_f is not None else [0.0] * 3
            dfilt = lpd.apply(deriv)
            prev_f = f
            meas = AttitudeMeas(x[6:9], tuple(f))
        else:
            meas = AttitudeMeas(x[6:9], rates)
        torque, state, _ = law.step(state, meas, cmd, dt)
        if gyro:
            # undo the law's raw-difference D term, apply PX4's filtered one
            raw = list(deriv)
            torque = tuple(torque[i] + (pc_d(pc, i) * raw[i] - pc_d(pc, i) * dfilt[i]) * law.tau_max[i]
                           for i in range(3))
        u, _ = mix(P, cmd.thrust_n, *torque)
        if tau_m > 0.0:
            f_cmd = _rotor_forces(P, u)
            if rotors is None:
                rotors = list(f_cmd)
            a = dt / tau_m
            rotors = [fr + a * (fc - fr) for fr, fc in zip(rotors, f_cmd)]
            u = _u_from_rotors(P, rotors)
        for _ in range(sub):
            x = plant.step(x, u, (0.0,) * 6)
        t += dt
        n_step += 1
        if n_step % keep_every == 0:
            ts.append(t)
            out.append(q_ned_frd_from_paper_euler(*x[6:9]))
    return np.array(ts), fig.euler_from_q(out)


def pc_d(pc, i):
    return (pc.MC_ROLLRATE_D, pc.MC_PITCHRATE_D, pc.MC_YAWRATE_D)[i]


def _rotor_forces(P, u):
    """Per-rotor thrusts (N) of a realised (u_T, u_phi, u_theta, u_psi) (inverse of mix)."""
    ut, uph, uth, ups = u[:4]
    kt, l, kq = P.thrust_coeff, P.arm_length_m, P.torque_coeff
    a, b, c, d = ut, uph / l, uth / l, ups * kt / kq
    w13, w24 = 0.5 * (a + d), 0.5 * (a - d)
    return (0.5 * (w13 + c), 0.5 * (w24 + b), 0.5 * (w13 - c), 0.5 * (w24 - b))


def _u_from_rotors(P, f):
    kt, l, kq = P.thrust_coeff, P.arm_length_m, P.torque_coeff
    w1, w2, w3, w4 = (fi / kt for fi in f)
    return (kt * (w1 + w2 + w3 + w4), kt * l * (w2 - w4), kt * l * (w1 - w3),
            kq * (w1 - w2 + w3 - w4), w4 + w3 - w2 - w1)


def _quat_from_euler_ned(r, p, y):
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def figures(kind, axis, sp_t, sp, sp_arr, t, y, t0, t1):
    """Per-phase figures on one attitude series y(t): steps or chirp windows."""
    if kind == "steps":
        rows = []
        for ts, before, after in fig.find_steps(sp_t, sp[:, axis], t0, t1):
            s = after - before
            if abs(abs(s) - 0.2) < 0.05:
                rows.append(fig.step_figures(sp_t, sp[:, axis], t, y, ts, s, 1.2))
        return rows
    h0 = float(np.interp(t0, sp_t, sp_arr))
    spans = [tuple(np.interp([h0 + 5 * k, h0 + 5 * k + 5], sp_arr, sp_t)) for k in range(5)]
    return fig.chirp_windows(sp_t, sp[:, axis], t, y, spans)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tlog", type=Path, default=fig.DATA / "sysid_attitude_offboard.tlog")
    ap.add_argument("--params", type=Path, default=fig.DATA / "params_sihsim_quadx_defaults.csv")
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "px4-sih.yaml")
    ap.add_argument("--variant", action="append", choices=VARIANTS,
                    help="cumulative variants to fly (default: all, in order)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from offboard.config import load_config

    cfg = load_config(args.config)
    params = read_params(args.params)
    recs = fig.read_tlog(args.tlog, fig.TYPES)
    sid = fig.px4_sysid(recs)
    _, att_t, att = fig.series(recs, "ATTITUDE", sid, ["roll", "pitch", "yaw", "rollspeed",
                                                         "pitchspeed", "yawspeed"])
    _, lp_t, lp = fig.series(recs, "LOCAL_POSITION_NED", sid, ["vx", "vy", "vz"])
    rows = [(a, m) for a, s, m in recs["SET_ATTITUDE_TARGET"] if m.target_system == sid]
    sp_arr = np.array([a for a, _ in rows])
    sp_t = np.array([m.time_boot_ms for _, m in rows], dtype=float) / 1000.0
    sp_q = np.array([m.q for _, m in rows], dtype=float)
    sp_thr = np.array([m.thrust for _, m in rows], dtype=float)
    sp = fig.euler_from_q(sp_q)
    marks = [(m.time_boot_ms / 1000.0, m.value) for _, _, m in recs["NAMED_VALUE_INT"]
             if m.name.rstrip("\x00") == "phase"]
    ph = {n: (a, b) for _, n, a, b in fig.phase_windows(marks)}
    chosen = args.variant or list(VARIANTS)
    print(f"# replay of {args.tlog.name} into offboard/control/px4_cascade.py + plant_sitl/dynamics.py "
          f"({args.config.name} vehicle; attitude_controller.rate_hz {cfg.attitude_controller.rate_hz:g})")

    px4_figs = {}
    t_end = float(sp_t[-1])
    for start, settle, axis, kind in PHASES:
        t0, t1 = ph[start][0], min(ph[settle][1], t_end)
        px4_figs[start] = figures(kind, axis, sp_t, sp, sp_arr, att_t, att[:, axis], t0, t1)

    for name in chosen:
        vset = set(VARIANTS[:VARIANTS.index(name) + 1])     # cumulative, in VARIANTS order
        print(f"\n## variant {name}: {' '.join(v for v in VARIANTS if v in vset)}")
        for start, settle, axis, kind in PHASES:
            t0, t1 = ph[start][0], min(ph[settle][1], t_end)
            i0 = np.searchsorted(att_t, t0)
            j0 = min(np.searchsorted(lp_t, t0), len(lp_t) - 1)
            x0 = (*att[i0, :6], *lp[j0])
            t, e = simulate(vset, cfg, params, sp_t, sp_q, sp_thr, t0, t1, x0)
            sel = (att_t >= t0 + 0.1) & (att_t < t1)
            sim_i = np.interp(att_t[sel], t, e[:, axis])
            rms = float(np.sqrt(np.mean((sim_i - att[sel, axis]) ** 2)))
            d, r, _ = fig.best_delay(sp_t, sp[:, axis], t, e[:, axis], t0, t1)
            print(f"{start:12s} RMS(sim - PX4 ATTITUDE) {rms:.4f} rad; best-fit delay sim {1e3 * d:.0f} ms")
            f_sim = figures(kind, axis, sp_t, sp, sp_arr, t, e[:, axis], t0, t1)
            if kind == "steps":
                for a, b in zip(px4_figs[start], f_sim):
                    print(f"    0.2 rad step: t10 {_ms(b['t10'])} (PX4 {_ms(a['t10'])}) ms, "
                          f"rise 10-90 {_ms(b['rise'])} (PX4 {_ms(a['rise'])}) ms, overshoot "
                          f"{b['overshoot_pct']:.1f} (PX4 {a['overshoot_pct']:.1f}) %")
            else:
                for a, b in zip(px4_figs[start], f_sim):
                    print(f"    f_c {a[2]:.2f} Hz: amplitude ratio {b[3]:.3f} (PX4 {a[3]:.3f}, "
                          f"{100 * (b[3] / a[3] - 1):+.0f} %), phase {b[4]:.0f} (PX4 {a[4]:.0f}) deg")
    return 0


def _ms(x):
    return "-" if x is None else f"{1e3 * x:.0f}"


if __name__ == "__main__":
    sys.exit(main())
