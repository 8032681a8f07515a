"""How the autopilot flies each of its modes, one autopilot tick at a time: the reference the
vehicle's position controller follows (Hold, with the brake and the go-to of DO_REPOSITION;
TAKEOFF; LAND and RTL at PX4's speeds; the mission items; ORBIT; POSCTL and ALTCTL from the
sticks) or, in OFFBOARD, the setpoint the stream gave. Each function takes the
:class:`plant_sitl.autopilot.Autopilot` first; :data:`FLY` is the flight task of each mode
(any other mode holds).
"""

from __future__ import annotations

import math

from offboard.control import AttitudeThrustCmd, RefSample

from . import mission as mp
from . import navigator as nv
from . import wire
from .setpoint_rx import SetpointKind
from .wire import SEV_INFO


def ref(ap, pos, vel=(0.0, 0.0, 0.0), yaw=None, yaw_rate=0.0) -> RefSample:
    return RefSample(tuple(pos), tuple(vel), (0.0, 0.0, 0.0),
                     ap._ref_yaw if yaw is None else yaw, yaw_rate)


def fly_hold(ap, t, dt) -> None:
    if ap._hold_ground and ap.v.on_ground:
        ap.v.motors_off()
        return
    ap._hold_ground = False
    if ap._brake is not None:
        b = ap._brake
        sp = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
        acc = ap.p["MPC_ACC_HOR"]
        if sp <= acc * dt or ap._hold_target is not None:
            ap._brake = None
        else:
            k = (sp - acc * dt) / sp
            ap._brake = (b[0] * k, b[1] * k, b[2] * k)
            r = ap._ref_pos
            ap._ref_pos = tuple(r[i] + ap._brake[i] * dt for i in range(3))
            dec = tuple(-acc * c / sp for c in b)
            ap.v.set_position_ref(RefSample(ap._ref_pos, ap._brake, dec, ap._ref_yaw, 0.0))
            return
    if ap._hold_target is not None:       # DO_REPOSITION: fly there, then hold
        target, yaw, speed = ap._hold_target
        turn_towards(ap, target, yaw, dt)
        pos, vel, _ = move_ref(ap, target, speed, dt)
        ap.v.set_position_ref(ref(ap, pos, vel))
        return
    ap.v.set_position_ref(ref(ap, ap._ref_pos))


def turn_towards(ap, target, yaw, dt) -> None:
    """PX4's auto yaw (MPC_YAW_MODE 0): face the next position, or the item's heading,
    at MPC_YAWRAUTO_MAX at most."""
    x = ap.v.x
    if yaw is None:
        de, dn = target[0] - x[0], target[1] - x[1]
        if math.hypot(de, dn) < 1.0:
            return
        yaw = math.atan2(dn, de)
    err = wire.wrap_pi(yaw - ap._ref_yaw)
    step = math.radians(ap.p["MPC_YAWRAUTO_MAX"]) * dt
    ap._ref_yaw = wire.wrap_pi(ap._ref_yaw + max(-step, min(step, err)))


def move_ref(ap, target, speed, dt):
    """Move the reference towards ``target`` at ``speed``; returns (pos, vel, arrived)."""
    r = ap._ref_pos
    d = [target[i] - r[i] for i in range(3)]
    n = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    step = speed * dt
    if n <= step or n == 0.0:
        ap._ref_pos = tuple(target)
        return ap._ref_pos, (0.0, 0.0, 0.0), True
    u = [c / n for c in d]
    ap._ref_pos = tuple(r[i] + u[i] * step for i in range(3))
    return ap._ref_pos, tuple(u[i] * speed for i in range(3)), False


def fly_takeoff(ap, t, dt) -> None:
    x = ap.v.x
    target = (ap._ref_pos[0], ap._ref_pos[1], ap._takeoff_alt)
    pos, vel, arrived = move_ref(ap, target, ap.p["MPC_TKO_SPEED"], dt)
    ap.v.set_position_ref(ref(ap, pos, vel))
    if arrived and abs(x[2] - ap._takeoff_alt) < 0.2:
        ap._event(t, SEV_INFO, "Takeoff complete, holding")
        if ap.failsafe is not None:
            ap.failsafe = wire.HOLD
        elif ap.cmd_mode is not None:
            ap.cmd_mode = wire.HOLD
        else:
            ap.user_mode = wire.HOLD
        ap._enter(wire.HOLD, t)
        ap._hold_ground = False
        ap._brake = None


def descent_speed(ap, h: float) -> float:
    p = ap.p
    fast, slow = p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_SPEED"]
    a1, a2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
    if h <= a2:
        return slow
    if h >= a1 or a1 <= a2:
        return fast
    return slow + (fast - slow) * (h - a2) / (a1 - a2)


def fly_land(ap, t, dt) -> None:
    if ap.landed or (ap._hold_ground and ap.v.on_ground):
        ap.v.motors_off()
        return
    ap._hold_ground = False
    h = max(ap.v.x[2], 0.0)
    vdn = descent_speed(ap, h)
    r = ap._ref_pos
    # the reference keeps going down (below the ground too), so touchdown is firm
    ap._ref_pos = (r[0], r[1], max(r[2] - vdn * dt, -1.0))
    ap.v.set_position_ref(ref(ap, ap._ref_pos, (0.0, 0.0, -vdn)))


def fly_rtl(ap, t, dt) -> None:
    if ap._rtl_phase == "land":
        fly_land(ap, t, dt)
        return
    if ap._hold_ground and ap.v.on_ground:
        ap.v.motors_off()
        return
    ap._hold_ground = False
    r = ap._ref_pos
    if ap._rtl_phase == "climb":
        pos, vel, arrived = move_ref(ap, (r[0], r[1], ap._rtl_alt), ap.p["MPC_Z_V_AUTO_UP"], dt)
        if arrived:
            ap._rtl_phase = "return"
    elif ap._rtl_phase == "return":
        home = ap.home_enu
        pos, vel, arrived = move_ref(ap, (home[0], home[1], ap._rtl_alt), ap.cruise_speed(), dt)
        if arrived:
            ap._rtl_phase = "land"
    else:
        pos, vel = r, (0.0, 0.0, 0.0)
    ap.v.set_position_ref(ref(ap, pos, vel))


def fly_offboard(ap, t, dt) -> None:
    sp = ap.sp
    x = ap.v.x
    if sp is None:                      # cannot happen armed (arming needs a signal)
        fly_hold(ap, t, dt)
        return
    if sp.kind == SetpointKind.ATTITUDE:
        ap.v.set_attitude(sp.att)
    elif sp.kind == SetpointKind.RATES:
        if ap._rate_att is None:
            ap._rate_att = (x[6], x[7], x[8])
        e = ap._rate_att
        w = tuple(0.0 if not math.isfinite(c) else c for c in sp.rates_flu)
        er = wire.euler_rates_from_body_rates_flu(e, w)
        ap._rate_att = (max(-1.2, min(1.2, e[0] + er[0] * dt)),
                        max(-1.2, min(1.2, e[1] + er[1] * dt)), e[2] + er[2] * dt)
        ap.v.set_attitude(AttitudeThrustCmd(ap._rate_att[0], ap._rate_att[1],
                                            ap._rate_att[2], sp.thrust_n, er[2]))
    else:
        pos = sp.pos_enu_m
        vel = sp.vel_enu_m_s
        acc = sp.acc_enu_m_s2
        if pos is not None and any(map(math.isnan, pos)):
            # axes not given follow the vehicle (PX4: NaN = not controlled)
            pos = tuple(x[i] if math.isnan(pos[i]) else pos[i] for i in range(3))
        if vel is not None and any(map(math.isnan, vel)):
            vel = tuple((x[3 + i] if pos is None else 0.0) if math.isnan(vel[i]) else vel[i]
                        for i in range(3))
        if acc is not None:
            acc = tuple(0.0 if math.isnan(a) else a for a in acc)
        if pos is None:
            # velocity (or acceleration) control: the reference position follows the vehicle
            pos = (x[0], x[1], x[2])
        if vel is None:
            # acceleration alone: no velocity feedback (the vehicle's own velocity)
            vel = (x[3], x[4], x[5]) if acc is not None else (0.0, 0.0, 0.0)
        yr = sp.yaw_rate_rad_s or 0.0
        if sp.yaw_enu_rad is not None:
            ap._ref_yaw = sp.yaw_enu_rad
        elif yr:
            ap._ref_yaw = wire.wrap_pi(ap._ref_yaw + yr * dt)
        acc = (0.0, 0.0, 0.0) if acc is None else acc
        ap.v.set_position_ref(RefSample(tuple(pos), tuple(vel), acc, ap._ref_yaw, yr))


# ------------------------------------------------------------------ AUTO.MISSION
def fly_mission(ap, t, dt) -> None:
    items = ap.mp.mission
    nav = ap.nav
    if ap._mission_ver != ap.mp.changed[mp.MISSION]:
        ap._mission_ver = ap.mp.changed[mp.MISSION]
        nav.reset(min(ap.mp.current_seq, max(len(items) - 1, 0)))
    if not items or nav.finished:
        fly_hold(ap, t, dt)
        return
    x = ap.v.x
    here = (x[0], x[1], x[2])
    nav.started = True
    # items without a position are done at once (bounded: a DO_JUMP loop ends here)
    for _ in range(len(items) + 1):
        it = items[nav.seq]
        if it.frame in mp.GLOBAL_FRAMES:
            break
        if it.command == mp.NAV_RTL:
            nav.item_reached(len(items))
            ap.command_mode(t, wire.RTL)
            return
        if it.command == mp.DO_JUMP:
            done = nav.jumps.get(nav.seq, 0)
            if done < int(it.param2) and 0 <= int(it.param1) < len(items):
                nav.jumps[nav.seq] = done + 1
                nav.set_current(int(it.param1))
                continue
        elif it.command == mp.DO_CHANGE_SPEED:
            ap.change_speed(t, it.param2)
        elif it.command == mp.DO_SET_HOME:
            if it.param1 == 1.0:
                ap.set_home(here)
            else:
                ap.set_home(ap.proj.enu_from_global(it.lat_deg, it.lon_deg, it.z))
        nav.item_reached(len(items))
        if nav.finished:
            fly_hold(ap, t, dt)
            return
    else:
        fly_hold(ap, t, dt)
        return
    p = ap.p
    tgt = nv.item_target(it, ap.proj, ap.proj.origin.alt_m + ap.home_enu[2], here)
    alt_rad = p["NAV_MC_ALT_RAD"]
    if nav.phase is None:
        ap._hold_ground = False
        if ap.landed or not ap.taken_off and ap.v.on_ground:
            nav.phase = ("climb", max(tgt.pos_enu_m[2], x[2] + p["MIS_TAKEOFF_ALT"]))
        else:
            nav.phase = ("fly", None)
        ap._ref_pos = here if ap.v.on_ground else ap._ref_pos
    kind = nav.phase[0]
    if kind == "climb":
        alt = nav.phase[1]
        pos, vel, _ = move_ref(ap, (ap._ref_pos[0], ap._ref_pos[1], alt), p["MPC_TKO_SPEED"], dt)
        ap.v.set_position_ref(ref(ap, pos, vel))
        if abs(x[2] - alt) <= alt_rad:
            if it.command == mp.NAV_TAKEOFF:
                nav.item_reached(len(items))
            else:
                nav.phase = ("fly", None)
        return
    if it.command == mp.NAV_TAKEOFF:            # in the air: a take-off is a climb
        target = (ap._ref_pos[0], ap._ref_pos[1], max(tgt.pos_enu_m[2], ap._ref_pos[2]))
    elif it.command == mp.NAV_LAND:
        target = (tgt.pos_enu_m[0], tgt.pos_enu_m[1], ap._ref_pos[2])
    else:
        target = tgt.pos_enu_m
    if kind == "descend":
        fly_land(ap, t, dt)
        if ap.landed:
            nav.item_reached(len(items))
            nav.finished = True
        return
    turn_towards(ap, target, tgt.yaw_enu_rad, dt)
    speed = ap.cruise_speed() if it.command != mp.NAV_TAKEOFF else p["MPC_TKO_SPEED"]
    pos, vel, _ = move_ref(ap, target, speed, dt)
    ap.v.set_position_ref(ref(ap, pos, vel))
    d_xy = math.hypot(x[0] - target[0], x[1] - target[1])
    d_z = abs(x[2] - target[2])
    if kind == "fly" and d_xy <= nv.acceptance_radius(it, p) and d_z <= alt_rad:
        if it.command == mp.NAV_LAND:
            nav.phase = ("descend", None)
        elif it.command == mp.NAV_LOITER_UNLIM:
            nav.phase = ("loiter", None)        # stays until the mode or item changes
        else:
            hold = it.param1 if it.command in (mp.NAV_WAYPOINT, mp.NAV_LOITER_TIME) else 0.0
            nav.phase = ("hold", t + (hold if math.isfinite(hold) and hold > 0.0 else 0.0))
    if nav.phase[0] == "hold" and t >= nav.phase[1]:
        nav.item_reached(len(items))


# ------------------------------------------------------------------ orbit, manual
def fly_orbit(ap, t, dt) -> None:
    if ap._orbit is None:
        fly_hold(ap, t, dt)
        return
    centre, r, speed, ang = ap._orbit
    ang -= speed / max(r, 1e-3) * dt            # positive speed: clockwise from above
    ap._orbit[3] = ang
    pt = (centre[0] + r * math.cos(ang), centre[1] + r * math.sin(ang), centre[2])
    tang = (speed * math.sin(ang), -speed * math.cos(ang), 0.0)
    pos, vel, arrived = move_ref(ap, pt, ap.cruise_speed() + abs(speed), dt)
    acc = (0.0, 0.0, 0.0)
    if arrived:                                 # on the circle: tangential velocity and
        vel = tang                              # the centripetal acceleration v^2 / r
        a = speed * speed / max(r, 1e-3)
        acc = (-a * math.cos(ang), -a * math.sin(ang), 0.0)
    x = ap.v.x
    ap._ref_yaw = math.atan2(centre[1] - x[1], centre[0] - x[0])   # front to the centre
    ap.v.set_position_ref(RefSample(pos, vel, acc, ap._ref_yaw, 0.0))


def fly_posctl(ap, t, dt) -> None:
    st = ap._manual[1] if ap._manual is not None else nv.Sticks(0.0, 0.0, 0.0, 0.0)
    want, yaw_rate = nv.posctl_velocity(st, ap._ref_yaw, ap.p)
    # the horizontal setpoint moves at MPC_ACC_HOR at most (PX4's StickAccelerationXY)
    prev = ap._man_vel
    step = ap.p["MPC_ACC_HOR"] * dt
    dv = (want[0] - prev[0], want[1] - prev[1])
    n = math.hypot(*dv)
    if n > step:
        dv = (dv[0] * step / n, dv[1] * step / n)
    vel = (prev[0] + dv[0], prev[1] + dv[1], want[2])
    if want[0] == 0.0 and want[1] == 0.0 and n <= step:
        vel = (0.0, 0.0, want[2])
    ap._man_vel = vel
    if ap.v.on_ground and vel[2] <= 0.0:
        ap._ref_pos = (ap.v.x[0], ap.v.x[1], ap.v.x[2])
        ap.v.motors_off()
        return
    # PX4's FlightTaskManualPosition: a deflected stick is a velocity setpoint (the
    # position follows the vehicle on that axis), a centred one locks the position
    x = ap.v.x
    r = ap._ref_pos
    ap._ref_pos = tuple(x[i] + vel[i] * dt if vel[i] != 0.0 else r[i] for i in range(3))
    ap._ref_yaw = wire.wrap_pi(ap._ref_yaw + yaw_rate * dt)
    ap.v.set_position_ref(ref(ap, ap._ref_pos, vel, ap._ref_yaw, yaw_rate))


def fly_altctl(ap, t, dt) -> None:
    st = ap._manual[1] if ap._manual is not None else nv.Sticks(0.0, 0.0, 0.0, 0.0)
    x = ap.v.x
    roll, pitch, thrust_n, yaw_rate = nv.altctl_attitude(st, ap._ref_yaw, x[5],
                                                         ap.cfg.plant.weight_n, ap.p)
    if ap.v.on_ground and st.throttle <= ap.p["MAN_DEADZONE"]:
        ap.v.motors_off()
        return
    ap._ref_yaw = wire.wrap_pi(ap._ref_yaw + yaw_rate * dt)
    ap.v.set_attitude(AttitudeThrustCmd(roll, pitch, ap._ref_yaw, thrust_n, yaw_rate))


FLY = {wire.OFFBOARD: fly_offboard, wire.MISSION: fly_mission, wire.ORBIT: fly_orbit,
       wire.POSCTL: fly_posctl, wire.ALTCTL: fly_altctl, wire.TAKEOFF: fly_takeoff,
       wire.LAND: fly_land, wire.RTL: fly_rtl}
