"""PX4's multicopter inner loop as laws: attitude P on the quaternion error (mc_att_control),
rate PID (mc_rate_control), the gyro filters (sensors/vehicle_angular_velocity), the control
allocation (control_allocator, sequential desaturation) and SIH's motor model and
force/torque map (simulation/simulator_sih). The facts, with PX4 file paths and values:
docs/px4-sih-model.md.

Written in the paper frame (world ENU, body FLU) on quaternions (w, x, y, z). PX4 computes in
NED/FRD; every step of its attitude law (reduced attitude about the thrust axis, yaw weight,
canonical quaternion error) is equivariant under that change of frames, so the law here gives
PX4's rate setpoints with the body y and z components negated (FLU = FRD with y, z flipped).
Torques are PX4's normalised torques in FLU; the allocation's rows are given in FLU.

One call of :func:`px4_inner_step` is one PX4 control cycle (one SIH/IMU sample, 250 Hz for
the SIH airframe, IMU_INTEG_RATE): gyro filters -> rate PID on the rate setpoint of the
previous cycle (PX4's rate controller runs on the gyro, before the attitude controller has
published on the same sample) -> yaw-torque low-pass -> allocation -> SIH motor lag ->
the wrench the rotors give; and the attitude law's new rate setpoint for the next cycle.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .compile import law
from .types import Law, LawDiag

_FLT_EPSILON = 1.1920929e-07
# control_allocator ControlAllocationSequentialDesaturation.hpp: MINIMUM_YAW_MARGIN
_MINIMUM_YAW_MARGIN = 0.15
_ZERO3 = (0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- quaternions

@law
def quat_from_euler(r: float, p: float, y: float):
    """ZYX Euler angles -> unit quaternion (w, x, y, z) (PX4 Quatf(Eulerf))."""
    cr, sr = math.cos(0.5 * r), math.sin(0.5 * r)
    cp, sp = math.cos(0.5 * p), math.sin(0.5 * p)
    cy, sy = math.cos(0.5 * y), math.sin(0.5 * y)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@law
def quat_mul(a, b):
    """Hamilton product a * b."""
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@law
def quat_conj(q):
    return (q[0], -q[1], -q[2], -q[3])


@law
def quat_dcm_z(q):
    """Third column of the rotation matrix: the body z axis in the world frame."""
    a, b, c, d = q
    return (2.0 * (a * c + b * d), 2.0 * (c * d - a * b), a * a - b * b - c * c + d * d)


@law
def quat_canonical(q):
    """PX4 Quaternion::canonical(): the first element above FLT_EPSILON made positive."""
    for i in range(4):
        if abs(q[i]) > _FLT_EPSILON:
            if q[i] < 0.0:
                return (-q[0], -q[1], -q[2], -q[3])
            return q
    return q


@law
def quat_between(src, dst):
    """PX4 Quatf(src, dst): the shortest rotation taking src to dst (normal case; the
    antiparallel case returns the zero-angle sentinel the caller replaces, as PX4 does)."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dt = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    n2s = src[0] * src[0] + src[1] * src[1] + src[2] * src[2]
    n2d = dst[0] * dst[0] + dst[1] * dst[1] + dst[2] * dst[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dt < 0.0:
        # 180 degrees: any axis normal to src (PX4 picks the least aligned basis vector)
        ax, ay, az = abs(src[0]), abs(src[1]), abs(src[2])
        if ax < ay:
            bx, by, bz = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            bx, by, bz = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        cx = src[1] * bz - src[2] * by
        cy = src[2] * bx - src[0] * bz
        cz = src[0] * by - src[1] * bx
        w = 0.0
    else:
        w = dt + math.sqrt(n2s * n2d)
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


# ----------------------------------------------------------------------------- parameters

class Px4InnerGains(NamedTuple):
    """Everything :func:`px4_inner_step` reads; built by :func:`px4_inner_gains` from PX4
    parameters (names and units as PX4's). Torque-like tuples are (roll, pitch, yaw)."""
    att_p: tuple            # MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT
    yaw_weight: float       # MC_YAW_WEIGHT clipped to [0, 1]
    rate_max: tuple         # MC_*RATE_MAX in rad/s
    rate_p: tuple           # MC_*RATE_K x MC_*RATE_P
    rate_i: tuple           # K x I
    rate_d: tuple           # K x D
    rate_ff: tuple          # MC_*RATE_FF
    int_lim: tuple          # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM
    gyro_lpf: tuple         # LowPassFilter2p (b0, b1, b2, a1, a2) at IMU_GYRO_CUTOFF
    dgyro_alpha: float      # AlphaFilter alpha of the D-term at IMU_DGYRO_CUTOFF (1: off)
    yaw_tq_tau_s: float     # 1 / (2 pi MC_YAW_TQ_CUTOFF); 0: off
    mix: tuple              # 4 rows (thrust, roll, pitch, yaw): normalised allocation (FLU)
    effect: tuple           # 4 rows (roll, pitch, yaw): normalised effectiveness (FLU)
    motor_alpha: float      # SIH motor lag per cycle, dt / SIH_T_TAU (1: none)
    thrust_max_n: float     # SIH_T_MAX, per rotor
    wrench: tuple           # 4 rows (roll, pitch, yaw) N m per unit motor command (FLU)


# The SIH quadrotor's parameters at its airframe defaults (10040_sihsim_quadx, PX4 main of
# 2026-03; ../shared/data/px4-sih/params_sihsim_quadx_defaults.csv): what the law reads.
SIH_QUADX_DEFAULTS = {
    "MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
    "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
    "MC_ROLLRATE_FF": 0.0, "MC_ROLLRATE_K": 1.0,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
    "MC_PITCHRATE_FF": 0.0, "MC_PITCHRATE_K": 1.0,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0,
    "MC_YAWRATE_FF": 0.0, "MC_YAWRATE_K": 1.0,
    "MC_RR_INT_LIM": 0.3, "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3,
    "MC_YAW_TQ_CUTOFF": 2.0, "IMU_GYRO_CUTOFF": 40.0, "IMU_DGYRO_CUTOFF": 20.0,
    "IMU_INTEG_RATE": 250.0, "IMU_GYRO_RATEMAX": 800.0,
    "SIH_T_MAX": 5.0, "SIH_Q_MAX": 0.1, "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2,
    "SIH_T_TAU": 0.05, "SIH_MASS": 1.0, "SIH_IXX": 0.025, "SIH_IYY": 0.025, "SIH_IZZ": 0.03,
    "SIH_KDV": 1.0, "SIH_KDW": 0.025, "CA_ROTOR_COUNT": 4.0,
    "CA_ROTOR0_PX": 1.0, "CA_ROTOR0_PY": 1.0, "CA_ROTOR0_KM": 0.05, "CA_ROTOR0_CT": 6.5,
    "CA_ROTOR1_PX": -1.0, "CA_ROTOR1_PY": -1.0, "CA_ROTOR1_KM": 0.05, "CA_ROTOR1_CT": 6.5,
    "CA_ROTOR2_PX": 1.0, "CA_ROTOR2_PY": -1.0, "CA_ROTOR2_KM": -0.05, "CA_ROTOR2_CT": 6.5,
    "CA_ROTOR3_PX": -1.0, "CA_ROTOR3_PY": 1.0, "CA_ROTOR3_KM": -0.05, "CA_ROTOR3_CT": 6.5,
}


def loop_rate_hz(params) -> float:
    """PX4 SIH's lockstep rate: min(IMU_GYRO_RATEMAX, IMU_INTEG_RATE), 200-2000 Hz
    (simulator_sih/sih.cpp lockstep_loop)."""
    p = {**SIH_QUADX_DEFAULTS, **params}
    rate = min(p["IMU_GYRO_RATEMAX"], p["IMU_INTEG_RATE"])
    if rate <= 0:
        rate = 400.0
    interval_us = min(max(round(1e6 / rate), 500), 5000)
    return 1e6 / interval_us


def lpf2p_coeffs(sample_hz: float, cutoff_hz: float):
    """PX4 math::LowPassFilter2p coefficients (b0, b1, b2, a1, a2); a pass-through when the
    cutoff is off (<= 0) or at/above Nyquist."""
    if cutoff_hz <= 0.0 or cutoff_hz >= sample_hz / 2.0:
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    fr = sample_hz / cutoff_hz
    ohm = math.tan(math.pi / fr)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c,
            (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)


def alpha_from_cutoff(sample_hz: float, cutoff_hz: float) -> float:
    """PX4 AlphaFilter::setCutoffFreq(sample, cutoff): dt / (dt + 1 / (2 pi f)); 1 (no
    filtering) for an invalid cutoff, as VehicleAngularVelocity falls back to."""
    if cutoff_hz <= 0.0 or cutoff_hz >= sample_hz / 2.0:
        return 1.0
    dt = 1.0 / sample_hz
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


def px4_allocation(params):
    """(mix, effect) in FLU from the CA_ROTORn_* geometry, as PX4's
    ControlAllocationPseudoInverse computes them: the pseudo-inverse of the effectiveness
    matrix, roll and pitch columns divided by sqrt(|col|^2 / (n_nonzero / 2)) (the larger of
    the two), yaw by its largest entry, thrust by the mean |entry|, entries below 1e-3 zeroed;
    effect = the effectiveness rows times the same scales (effect x mix = identity)."""
    import numpy as np
    p = {**SIH_QUADX_DEFAULTS, **params}
    n = int(p["CA_ROTOR_COUNT"])
    if n != 4:
        raise ValueError(f"CA_ROTOR_COUNT {n}: the SIH quadrotor law takes 4 rotors")
    B = np.zeros((4, n))          # rows: roll, pitch, yaw, thrust_z (FRD), axis (0, 0, -1)
    for i in range(n):
        px, py = p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"]
        ct, km = p[f"CA_ROTOR{i}_CT"], p[f"CA_ROTOR{i}_KM"]
        # ActuatorEffectivenessRotors: moment = ct (position x axis) - ct km axis
        B[0, i] = -ct * py
        B[1, i] = ct * px
        B[2, i] = ct * km
        B[3, i] = -ct
    M = np.linalg.pinv(B)         # (n, 4)
    def col_scale(j: int) -> float:         # sqrt(|col|^2 / (n_nonzero / 2)), 1 if none
        nz = int(np.sum(np.abs(M[:, j]) > 1e-3))
        return math.sqrt(float(M[:, j] @ M[:, j]) / (nz / 2.0)) if nz else 1.0
    s_rp = max(col_scale(0), col_scale(1))
    s = np.array([s_rp, s_rp, float(M[:, 2].max()), float(np.mean(np.abs(M[:, 3])))])
    Mn = M / s
    Mn[np.abs(Mn) < 1e-3] = 0.0
    En = B * s[:, None]
    flu = np.array([1.0, -1.0, -1.0])          # FRD -> FLU on (roll, pitch, yaw)
    # mix rows (thrust, roll, pitch, yaw): a normalised collective T in [0, 1] gives
    # actuator -T x (thrust_z column) (PX4's thrust_z setpoint is -T)
    mix = tuple((float(-Mn[i, 3]), float(Mn[i, 0] * flu[0]), float(Mn[i, 1] * flu[1]),
                 float(Mn[i, 2] * flu[2])) for i in range(n))
    effect = tuple(tuple(float(En[a, i] * flu[a]) for i in range(n)) for a in range(3))
    return mix, effect


def sih_wrench(params):
    """SIH's quadrotor torque per unit motor command (sih.cpp generate_force_and_torques), FLU:
    rows (roll, pitch, yaw), one entry per motor; thrust is SIH_T_MAX x the sum."""
    p = {**SIH_QUADX_DEFAULTS, **params}
    lr, lp, t, q = p["SIH_L_ROLL"], p["SIH_L_PITCH"], p["SIH_T_MAX"], p["SIH_Q_MAX"]
    frd = ((-lr * t, lr * t, lr * t, -lr * t), (lp * t, -lp * t, lp * t, -lp * t),
           (q, q, -q, -q))
    return (frd[0], tuple(-v for v in frd[1]), tuple(-v for v in frd[2]))


def px4_inner_gains(params=None, loop_hz: float | None = None) -> Px4InnerGains:
    """The law's gains from PX4 parameters (a mapping name -> value; missing names take the
    SIH quadrotor's defaults), at ``loop_hz`` (default: SIH's lockstep rate)."""
    p = {**SIH_QUADX_DEFAULTS, **(params or {})}
    fs = loop_rate_hz(p) if loop_hz is None else float(loop_hz)
    yw = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
    yaw_p = p["MC_YAW_P"] / yw if yw > 1e-4 else p["MC_YAW_P"]
    k = (p["MC_ROLLRATE_K"], p["MC_PITCHRATE_K"], p["MC_YAWRATE_K"])
    axes = ("ROLL", "PITCH", "YAW")
    mix, effect = px4_allocation(p)
    tau = p["SIH_T_TAU"]
    dt = 1.0 / fs
    cut = p["MC_YAW_TQ_CUTOFF"]
    return Px4InnerGains(
        att_p=(p["MC_ROLL_P"], p["MC_PITCH_P"], yaw_p),
        yaw_weight=yw,
        rate_max=tuple(math.radians(p[f"MC_{a}RATE_MAX"]) for a in axes),
        rate_p=tuple(k[i] * p[f"MC_{a}RATE_P"] for i, a in enumerate(axes)),
        rate_i=tuple(k[i] * p[f"MC_{a}RATE_I"] for i, a in enumerate(axes)),
        rate_d=tuple(k[i] * p[f"MC_{a}RATE_D"] for i, a in enumerate(axes)),
        rate_ff=tuple(p[f"MC_{a}RATE_FF"] for a in axes),
        int_lim=(p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"]),
        gyro_lpf=lpf2p_coeffs(fs, p["IMU_GYRO_CUTOFF"]),
        dgyro_alpha=alpha_from_cutoff(fs, p["IMU_DGYRO_CUTOFF"]),
        yaw_tq_tau_s=1.0 / (2.0 * math.pi * cut) if cut > _FLT_EPSILON else 0.0,
        mix=mix, effect=effect,
        motor_alpha=min(dt / tau, 1.0) if tau > 0.0 else 1.0,
        thrust_max_n=p["SIH_T_MAX"],
        wrench=sih_wrench(p),
    )


# ----------------------------------------------------------------------------- the laws

@law
def px4_attitude_rates(g, q, qd, yawspeed: float):
    """mc_att_control AttitudeControl::update: body-rate setpoint (FLU) for attitude q and
    setpoint qd, with the reduced attitude (tilt first), the yaw weight, P gains, the
    yaw-rate feed-forward about the world vertical (NaN: none) and the rate limits."""
    e_z = quat_dcm_z(q)
    e_z_d = quat_dcm_z(qd)
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = quat_mul(qd_red, q)
    qd_dyaw = quat_canonical(quat_mul(quat_conj(qd_red), qd))
    w = min(max(qd_dyaw[0], -1.0), 1.0)
    z = min(max(qd_dyaw[3], -1.0), 1.0)
    yw = g.yaw_weight
    qd_new = quat_mul(qd_red, (math.cos(yw * math.acos(w)), 0.0, 0.0, math.sin(yw * math.asin(z))))
    qe = quat_canonical(quat_mul(quat_conj(q), qd_new))
    kp = g.att_p
    r0 = 2.0 * qe[1] * kp[0]
    r1 = 2.0 * qe[2] * kp[1]
    r2 = 2.0 * qe[3] * kp[2]
    if math.isfinite(yawspeed):
        zb = quat_dcm_z(quat_conj(q))        # world z in the body frame
        r0 += zb[0] * yawspeed
        r1 += zb[1] * yawspeed
        r2 += zb[2] * yawspeed
    lim = g.rate_max
    return (min(max(r0, -lim[0]), lim[0]), min(max(r1, -lim[1]), lim[1]),
            min(max(r2, -lim[2]), lim[2]))


@law
def lpf2p_step(c, d1: float, d2: float, x: float):
    """One sample of PX4's LowPassFilter2p (direct form II): (y, d1, d2)."""
    d0 = x - d1 * c[3] - d2 * c[4]
    return d0 * c[0] + d1 * c[1] + d2 * c[2], d0, d1


@law
def lpf2p_reset(c, x: float) -> float:
    """The delay elements for a steady input x (LowPassFilter2p::reset)."""
    s = 1.0 + c[3] + c[4]
    return x / s if abs(s) > _FLT_EPSILON else x


@law
def rate_integral(g, i: int, integ: float, err: float, sat_pos: bool, sat_neg: bool,
                  dt: float) -> float:
    """RateControl::updateIntegral for one axis: no further windup into a saturated
    direction, the I gain reduced for large errors (400 deg/s rule), the integral clamped."""
    if sat_pos:
        err = min(err, 0.0)
    if sat_neg:
        err = max(err, 0.0)
    f = err / math.radians(400.0)
    f = max(0.0, 1.0 - f * f)
    v = integ + f * g.rate_i[i] * err * dt
    if not math.isfinite(v):
        return integ
    lim = g.int_lim[i]
    return min(max(v, -lim), lim)


@law
def desaturation_gain(v, sp, lo: float, hi: float) -> float:
    """ControlAllocationSequentialDesaturation::computeDesaturationGain (4 actuators)."""
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        if abs(v[i]) < 0.2:
            continue
        if sp[i] < lo:
            k = (lo - sp[i]) / v[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if sp[i] > hi:
            k = (hi - sp[i]) / v[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


@law
def desaturate(v, sp, lo: float, hi: float, increase_only: bool):
    """desaturateActuators: move sp along v to undo the saturation, then half again."""
    k = desaturation_gain(v, sp, lo, hi)
    if increase_only and k < 0.0:
        return sp
    sp = (sp[0] + k * v[0], sp[1] + k * v[1], sp[2] + k * v[2], sp[3] + k * v[3])
    k = 0.5 * desaturation_gain(v, sp, lo, hi)
    return (sp[0] + k * v[0], sp[1] + k * v[1], sp[2] + k * v[2], sp[3] + k * v[3])


@law
def px4_allocate(mix, thrust: float, roll: float, pitch: float, yaw: float):
    """Sequential desaturation with airmode disabled (MC_AIRMODE 0): thrust may only be
    reduced, roll and pitch are reduced to fit, yaw is mixed last with a 15 % margin above
    full thrust; then the actuators are clipped to [0, 1]. Returns the 4 motor commands."""
    m0, m1, m2, m3 = mix
    sp = (m0[0] * thrust + m0[1] * roll + m0[2] * pitch, m1[0] * thrust + m1[1] * roll + m1[2] * pitch,
          m2[0] * thrust + m2[1] * roll + m2[2] * pitch, m3[0] * thrust + m3[1] * roll + m3[2] * pitch)
    # PX4's desaturation vector for thrust is the thrust_z column, -(thrust row) here
    vt = (-m0[0], -m1[0], -m2[0], -m3[0])
    sp = desaturate(vt, sp, 0.0, 1.0, True)
    sp = desaturate((m0[1], m1[1], m2[1], m3[1]), sp, 0.0, 1.0, False)
    sp = desaturate((m0[2], m1[2], m2[2], m3[2]), sp, 0.0, 1.0, False)
    vy = (m0[3], m1[3], m2[3], m3[3])
    sp = (sp[0] + vy[0] * yaw, sp[1] + vy[1] * yaw, sp[2] + vy[2] * yaw, sp[3] + vy[3] * yaw)
    sp = desaturate(vy, sp, 0.0, 1.0 + _MINIMUM_YAW_MARGIN, False)
    sp = desaturate(vt, sp, 0.0, 1.0, True)
    return (min(max(sp[0], 0.0), 1.0), min(max(sp[1], 0.0), 1.0),
            min(max(sp[2], 0.0), 1.0), min(max(sp[3], 0.0), 1.0))


class Px4InnerState(NamedTuple):
    rate_sp: tuple        # the attitude law's last rate setpoint (used next cycle)
    integ: tuple          # rate integrators
    lpf: tuple            # gyro LowPassFilter2p delay elements (d1, d2) x 3
    rate_prev: tuple      # last filtered rate (the D-term's difference)
    accel: tuple          # D-term AlphaFilter states
    yaw_torque: float     # MC_YAW_TQ_CUTOFF filter state
    sat: tuple            # allocator saturation flags (pos x 3, neg x 3) of the last cycle
    motors: tuple         # SIH's lagged motor commands, 4


@law
def px4_inner_step(g, s, q, rate_raw, qd, thrust: float, yawspeed: float, dt: float,
                   landed: bool):
    """One PX4 control cycle (module doc). ``q`` attitude (estimate), ``rate_raw`` gyro (FLU),
    ``qd`` attitude setpoint, ``thrust`` normalised collective in [0, 1], ``yawspeed`` the
    yaw-rate feed-forward (NaN: none). Returns (new state, (u_T N, tau_x, tau_y, tau_z N m),
    normalised torque (3), saturated)."""
    c = g.gyro_lpf
    (a1, a2), (b1, b2), (e1, e2) = s.lpf
    w0, a1, a2 = lpf2p_step(c, a1, a2, rate_raw[0])
    w1, b1, b2 = lpf2p_step(c, b1, b2, rate_raw[1])
    w2, e1, e2 = lpf2p_step(c, e1, e2, rate_raw[2])
    inv_dt = 1.0 / dt
    al = g.dgyro_alpha
    acc0 = s.accel[0] + al * ((w0 - s.rate_prev[0]) * inv_dt - s.accel[0])
    acc1 = s.accel[1] + al * ((w1 - s.rate_prev[1]) * inv_dt - s.accel[1])
    acc2 = s.accel[2] + al * ((w2 - s.rate_prev[2]) * inv_dt - s.accel[2])
    sp = s.rate_sp
    kp, kd, kf = g.rate_p, g.rate_d, g.rate_ff
    e0, e1r, e2r = sp[0] - w0, sp[1] - w1, sp[2] - w2
    t0 = kp[0] * e0 + s.integ[0] - kd[0] * acc0 + kf[0] * sp[0]
    t1 = kp[1] * e1r + s.integ[1] - kd[1] * acc1 + kf[1] * sp[1]
    t2 = kp[2] * e2r + s.integ[2] - kd[2] * acc2 + kf[2] * sp[2]
    sat = s.sat
    if landed:
        integ = s.integ
    else:
        integ = (rate_integral(g, 0, s.integ[0], e0, sat[0], sat[3], dt),
                 rate_integral(g, 1, s.integ[1], e1r, sat[1], sat[4], dt),
                 rate_integral(g, 2, s.integ[2], e2r, sat[2], sat[5], dt))
    yt = s.yaw_torque
    if g.yaw_tq_tau_s > 0.0:
        yt = yt + dt / (g.yaw_tq_tau_s + dt) * (t2 - yt)
    else:
        yt = t2
    t2 = yt
    u_sp = px4_allocate(g.mix, thrust, t0, t1, t2)
    # what the clipped actuators give, against what was asked: the allocator's status
    ef = g.effect
    al0 = ef[0][0] * u_sp[0] + ef[0][1] * u_sp[1] + ef[0][2] * u_sp[2] + ef[0][3] * u_sp[3]
    al1 = ef[1][0] * u_sp[0] + ef[1][1] * u_sp[1] + ef[1][2] * u_sp[2] + ef[1][3] * u_sp[3]
    al2 = ef[2][0] * u_sp[0] + ef[2][1] * u_sp[1] + ef[2][2] * u_sp[2] + ef[2][3] * u_sp[3]
    un0, un1, un2 = t0 - al0, t1 - al1, t2 - al2
    achieved = un0 * un0 + un1 * un1 + un2 * un2 < 1e-6
    if achieved:
        new_sat = (False, False, False, False, False, False)
    else:
        new_sat = (un0 > _FLT_EPSILON, un1 > _FLT_EPSILON, un2 > _FLT_EPSILON,
                   un0 < -_FLT_EPSILON, un1 < -_FLT_EPSILON, un2 < -_FLT_EPSILON)
    # SIH: first-order motor lag, then thrust and torque of the four rotors
    ma = g.motor_alpha
    m = s.motors
    u0 = m[0] + ma * (u_sp[0] - m[0])
    u1 = m[1] + ma * (u_sp[1] - m[1])
    u2 = m[2] + ma * (u_sp[2] - m[2])
    u3 = m[3] + ma * (u_sp[3] - m[3])
    wr = g.wrench
    ut = g.thrust_max_n * (u0 + u1 + u2 + u3)
    mx = wr[0][0] * u0 + wr[0][1] * u1 + wr[0][2] * u2 + wr[0][3] * u3
    my = wr[1][0] * u0 + wr[1][1] * u1 + wr[1][2] * u2 + wr[1][3] * u3
    mz = wr[2][0] * u0 + wr[2][1] * u1 + wr[2][2] * u2 + wr[2][3] * u3
    # the attitude law on this sample: the rate setpoint the rate loop uses next cycle
    rate_sp = px4_attitude_rates(g, q, qd, yawspeed)
    new = Px4InnerState(rate_sp, integ, ((a1, a2), (b1, b2), (e1, e2)), (w0, w1, w2),
                        (acc0, acc1, acc2), yt, new_sat, (u0, u1, u2, u3))
    return new, (ut, mx, my, mz), (t0, t1, t2), not achieved


@law
def px4_inner_euler_step(g, full_n: float, s, roll: float, pitch: float, yaw: float, rate_raw,
                         cmd, dt: float, landed: bool):
    """:func:`px4_inner_step` on the SITL's attitude command: attitude and ``cmd``'s
    (roll, pitch, yaw) as ZYX Euler angles (paper frame), ``cmd[3]`` the collective in N
    (``full_n`` at normalised thrust 1, clipped to [0, 1]), ``cmd[4]`` the yaw-rate
    feed-forward. What :meth:`Px4InnerLoop.step` and the compiled SITL vehicle both call."""
    thrust = cmd[3] / full_n
    thrust = 0.0 if thrust < 0.0 else (1.0 if thrust > 1.0 else thrust)
    return px4_inner_step(g, s, quat_from_euler(roll, pitch, yaw), rate_raw,
                          quat_from_euler(cmd[0], cmd[1], cmd[2]), thrust, cmd[4], dt, landed)


def px4_inner_initial(g: Px4InnerGains, rate_raw=(0.0, 0.0, 0.0), thrust: float = 0.0,
                      rate_sp=(0.0, 0.0, 0.0)) -> Px4InnerState:
    """A settled state: filters at the current rate, motors at the collective ``thrust``."""
    c = g.gyro_lpf
    d = tuple((lpf2p_reset(c, r), lpf2p_reset(c, r)) for r in rate_raw)
    return Px4InnerState(tuple(rate_sp), (0.0, 0.0, 0.0), d, tuple(rate_raw), (0.0, 0.0, 0.0),
                         0.0, (False,) * 6, (thrust,) * 4)


def full_scale_thrust_n(vehicle) -> float:
    """Total thrust at normalised thrust 1 according to the vehicle's thrust model."""
    tm = vehicle.thrust_model
    if tm.kind == "rotor_max":
        return 4.0 * vehicle.rotor_thrust_max_n
    return vehicle.mass_kg * vehicle.gravity_m_s2 / tm.hover_thrust_norm


class Px4InnerLoop(Law):
    """PX4's inner loop with SIH's motors as an attitude law of the SITL
    (``attitude_controller.law: px4``). Unlike the sliding-mode laws it gives the wrench the
    rotors deliver, ``(u_T N, tau_x, tau_y, tau_z N m)``, not a torque demand for a mixer:
    the allocation and the motors are part of it (``gives_wrench``).

    ``px4``: a mapping or dataclass of PX4 parameters (Px4InnerConfig); ``plant``: the vehicle
    (rotor_thrust_max_n or its thrust model's full scale / 4 is SIH_T_MAX, torque_coeff /
    thrust_coeff x SIH_T_MAX is SIH_Q_MAX, arm_length_m is SIH_L_ROLL and SIH_L_PITCH)."""

    gives_wrench = True

    def __init__(self, px4, plant, rate_hz: float):
        params = dict(px4) if isinstance(px4, dict) else {
            k: getattr(px4, k) for k in px4.__dataclass_fields__}
        self.full_n = full_scale_thrust_n(plant)
        t_max = self.full_n / 4.0
        params.update(SIH_T_MAX=t_max, SIH_L_ROLL=plant.arm_length_m,
                      SIH_L_PITCH=plant.arm_length_m,
                      SIH_Q_MAX=plant.torque_coeff / plant.thrust_coeff * t_max)
        self.gains = px4_inner_gains(params, rate_hz)

    def initial_state(self) -> Px4InnerState:
        return px4_inner_initial(self.gains)

    def step(self, state, meas, cmd, dt: float, adapt: bool = True):
        """(wrench, state, LawDiag(normalised torque, 0, saturated)); ``adapt`` False holds the
        rate integrators (PX4: landed)."""
        (r, p, y), rates = meas
        s, wrench, tn, sat = px4_inner_euler_step(self.gains, self.full_n, state, r, p, y, rates,
                                                  cmd, dt, not adapt)
        return wrench, s, LawDiag(tn, _ZERO3, sat)
