"""A PX4-style cascade for comparison: position P -> velocity PID -> thrust vector
(PositionControl.cpp), attitude P on the quaternion error -> rate PID (AttitudeControl,
rate_control). Written in the paper frame (ENU, FLU); PX4's NED signs are flipped here.

What is kept from PX4's PositionControl: velocity and acceleration feed-forward, the velocity
limits, the derivative on the (filtered) measured acceleration, hover-thrust scaling of the
collective thrust, the tilt limit, the vertical-first thrust prioritisation with horizontal
margin, the vertical anti-windup, the horizontal tracking anti-windup and the integrator
limit. Thrust is PX4's normalised thrust, turned into Newtons with the vehicle's thrust model.

Rate-loop outputs are PX4's normalised torques (-1..1); they become N m by the vehicle's
maximum torque per axis, as PX4's allocation would map them onto the motors. The rate loop
acts on the paper model's Euler-angle rates (the model of eq. 1b identifies them with the
body rates).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .types import AttitudeMeas, AttitudeThrustCmd, Law, LawDiag, PositionMeas, RefSample
from .position import thrust_vector_to_attitude
from .px4_inner import full_scale_thrust_n, quat_conj, quat_from_euler, quat_mul

_ZERO3 = (0.0, 0.0, 0.0)


class Px4PosState(NamedTuple):
    vel_int: tuple[float, float, float]
    vel_prev: tuple[float, float, float]
    vel_dot: tuple[float, float, float]
    primed: bool


class Px4PositionControl(Law):
    VELD_LP_HZ = 5.0   # MPC_VELD_LP: low-pass of the velocity derivative

    def __init__(self, p, vehicle):
        self.kp = (p.MPC_XY_P, p.MPC_XY_P, p.MPC_Z_P)
        self.kv = (p.MPC_XY_VEL_P_ACC, p.MPC_XY_VEL_P_ACC, p.MPC_Z_VEL_P_ACC)
        self.ki = (p.MPC_XY_VEL_I_ACC, p.MPC_XY_VEL_I_ACC, p.MPC_Z_VEL_I_ACC)
        self.kd = (p.MPC_XY_VEL_D_ACC, p.MPC_XY_VEL_D_ACC, p.MPC_Z_VEL_D_ACC)
        self.vxy_max = p.MPC_XY_VEL_MAX
        self.vz_up = p.MPC_Z_VEL_MAX_UP
        self.vz_dn = p.MPC_Z_VEL_MAX_DN
        self.tilt = math.radians(p.MPC_TILTMAX_AIR)
        self.thr_min = max(p.MPC_THR_MIN, 10e-4)
        self.thr_max = p.MPC_THR_MAX
        self.xy_margin = p.MPC_THR_XY_MARG
        self.g = 9.80665   # PX4's CONSTANTS_ONE_G
        self.full_n = full_scale_thrust_n(vehicle)
        self.hover = vehicle.mass_kg * vehicle.gravity_m_s2 / self.full_n

    def initial_state(self) -> Px4PosState:
        return Px4PosState(_ZERO3, _ZERO3, _ZERO3, False)

    def step(self, state: Px4PosState, meas: PositionMeas, ref: RefSample, dt: float, adapt=True):
        p, v, _ = meas
        pd, vd, ad, yaw_sp, yaw_rate_sp = ref
        kp, kv, ki, kd = self.kp, self.kv, self.ki, self.kd
        # --- velocity derivative (PX4 uses the estimator's filtered acceleration)
        if state.primed and dt > 0.0:
            a = 1.0 - math.exp(-2.0 * math.pi * self.VELD_LP_HZ * dt)
            vdot = tuple(vf + a * ((vi - vp) / dt - vf)
                         for vi, vp, vf in zip(v, state.vel_prev, state.vel_dot))
        else:
            vdot = _ZERO3
        # --- _positionControl
        vsp_pos = [kp[i] * (pd[i] - p[i]) for i in range(3)]
        vff = vd
        # constrainXY: prioritise the position component, then fill with the feed-forward
        vx, vy = vsp_pos[0] + vff[0], vsp_pos[1] + vff[1]
        n = math.hypot(vx, vy)
        if n > self.vxy_max:
            n0 = math.hypot(vsp_pos[0], vsp_pos[1])
            if n0 >= self.vxy_max:
                vx, vy = vsp_pos[0] / n0 * self.vxy_max, vsp_pos[1] / n0 * self.vxy_max
            else:
                # largest s in [0,1] with |v0 + s vff| = vmax
                ax_, ay_ = vff[0], vff[1]
                A = ax_ * ax_ + ay_ * ay_
                B = 2.0 * (vsp_pos[0] * ax_ + vsp_pos[1] * ay_)
                C = n0 * n0 - self.vxy_max ** 2
                s = (-B + math.sqrt(max(B * B - 4 * A * C, 0.0))) / (2 * A) if A > 0 else 0.0
                vx, vy = vsp_pos[0] + s * ax_, vsp_pos[1] + s * ay_
        vz = min(max(vsp_pos[2] + vff[2], -self.vz_dn), self.vz_up)
        vel_sp = (vx, vy, vz)
        # --- _velocityControl
        vint = state.vel_int
        verr = [vel_sp[i] - v[i] for i in range(3)]
        acc = [kv[i] * verr[i] + vint[i] - kd[i] * vdot[i] + ad[i] for i in range(3)]
        # --- _accelerationControl (ENU: body z points up)
        g = self.g
        bz = (acc[0], acc[1], g)
        nb = math.sqrt(bz[0] ** 2 + bz[1] ** 2 + bz[2] ** 2)
        bz = (bz[0] / nb, bz[1] / nb, bz[2] / nb)
        # ControlMath::limitTilt
        cos_tilt = bz[2]
        if cos_tilt < math.cos(self.tilt):
            h = math.hypot(bz[0], bz[1])
            st, ct = math.sin(self.tilt), math.cos(self.tilt)
            bz = (bz[0] / h * st, bz[1] / h * st, ct)
        h_thr = self.hover
        collective = (acc[2] * (h_thr / g) + h_thr) / bz[2]
        collective = max(collective, self.thr_min)
        thr = [bz[0] * collective, bz[1] * collective, bz[2] * collective]
        # vertical anti-windup
        if (thr[2] <= self.thr_min and verr[2] <= 0.0) or (thr[2] >= self.thr_max and verr[2] >= 0.0):
            verr[2] = 0.0
        # prioritise vertical control while keeping a horizontal margin
        txy = math.hypot(thr[0], thr[1])
        tmax2 = self.thr_max ** 2
        alloc_h = min(txy, self.xy_margin)
        tz_max = math.sqrt(max(tmax2 - alloc_h * alloc_h, 0.0))
        sat = False
        if thr[2] > tz_max:
            thr[2], sat = tz_max, True
        txy_max = math.sqrt(max(tmax2 - thr[2] ** 2, 0.0))
        if txy > txy_max:
            thr[0], thr[1] = thr[0] / txy * txy_max, thr[1] / txy * txy_max
            sat = True
        # tracking anti-windup, horizontal
        prod = (thr[0] * g / h_thr, thr[1] * g / h_thr)
        if acc[0] ** 2 + acc[1] ** 2 > prod[0] ** 2 + prod[1] ** 2:
            lim = prod
        else:
            lim = (acc[0], acc[1])
        arw = 2.0 / kv[0] if kv[0] > 0 else 0.0
        verr[0] -= arw * (acc[0] - lim[0])
        verr[1] -= arw * (acc[1] - lim[1])
        if adapt:
            vi = [vint[i] + verr[i] * ki[i] * dt for i in range(3)]
            vi[2] = min(abs(vi[2]), g) * (1.0 if vi[2] >= 0 else -1.0)
            vint = (vi[0], vi[1], vi[2])
        full = self.full_n
        roll, pitch, ut = thrust_vector_to_attitude(thr[0] * full, thr[1] * full, thr[2] * full,
                                                    yaw_sp)
        cmd = AttitudeThrustCmd(roll, pitch, yaw_sp, ut, yaw_rate_sp)
        new = Px4PosState(vint, tuple(v), vdot, True)
        return cmd, new, LawDiag(tuple(verr), _ZERO3, sat)


class Px4AttState(NamedTuple):
    rate_int: tuple[float, float, float]
    rate_prev: tuple[float, float, float]
    primed: bool


class Px4AttitudeRateControl(Law):
    def __init__(self, p, vehicle):
        axes = ("ROLL", "PITCH", "YAW")
        self.att_p = tuple(getattr(p, f"MC_{a}_P") for a in axes)
        # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P, then the I and D gains
        self.rp, self.ri, self.rd = (tuple(getattr(p, f"MC_{a}RATE_{k}") for a in axes)
                                     for k in "PID")
        self.int_lim = (p.MC_RR_INT_LIM, p.MC_PR_INT_LIM, p.MC_YR_INT_LIM)
        self.rate_max = tuple(math.radians(getattr(p, f"MC_{a}RATE_MAX")) for a in axes)
        f_rotor = (vehicle.rotor_thrust_max_n if vehicle.rotor_thrust_max_n is not None
                   else full_scale_thrust_n(vehicle) / 4.0)
        l = vehicle.arm_length_m
        self.tau_max = (l * f_rotor, l * f_rotor,
                        vehicle.torque_coeff / vehicle.thrust_coeff * 2.0 * f_rotor)

    def initial_state(self) -> Px4AttState:
        return Px4AttState(_ZERO3, _ZERO3, False)

    def step(self, state: Px4AttState, meas: AttitudeMeas, cmd: AttitudeThrustCmd, dt: float,
             adapt=True):
        (r, p, y), rate = meas
        qd = quat_from_euler(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad)
        ew, ex, ey, ez = quat_mul(quat_conj(quat_from_euler(r, p, y)), qd)     # q^-1 * qd
        sgn = 1.0 if ew >= 0.0 else -1.0
        err = (2.0 * sgn * ex, 2.0 * sgn * ey, 2.0 * sgn * ez)
        rate_sp = [self.att_p[i] * err[i] for i in range(3)]
        rate_sp[2] += cmd.yaw_rate_rad_s
        rate_sp = [min(max(rate_sp[i], -self.rate_max[i]), self.rate_max[i]) for i in range(3)]
        prev = state.rate_prev if state.primed else rate
        rint = state.rate_int
        out = []
        new_int = []
        sat = False
        for i in range(3):
            e = rate_sp[i] - rate[i]
            ang_acc = (rate[i] - prev[i]) / dt if dt > 0 else 0.0
            u = self.rp[i] * e + rint[i] - self.rd[i] * ang_acc
            if u > 1.0:
                u, sat = 1.0, True
            elif u < -1.0:
                u, sat = -1.0, True
            # PX4 rate_control: reduce the I gain for large errors, clamp the integral
            i_factor = e / math.radians(400.0)
            i_factor = max(0.0, 1.0 - i_factor * i_factor)
            ni = rint[i] + i_factor * self.ri[i] * e * dt if adapt else rint[i]
            ni = min(max(ni, -self.int_lim[i]), self.int_lim[i])
            new_int.append(ni)
            out.append(u * self.tau_max[i])
        new = Px4AttState(tuple(new_int), tuple(rate), True)
        return (out[0], out[1], out[2]), new, LawDiag(tuple(rate_sp[i] - rate[i] for i in range(3)), _ZERO3, sat)
