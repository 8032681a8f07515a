"""The daemon's position samples and the flight on them: each LOCAL_POSITION_NED sample
through its gate (newer than the last, finite, with an attitude of the same age; dt from
the samples' time_boot_ms, clamped), then the setpoint of its phase: level and idle before
take-off, the take-off, track and descent references relative to the take-off point
(with the safety fence around it), the hover hold while landing; each setpoint sent, with a
TIMESYNC request behind it now and then, and traced (one row of TRACE_FIELDS per sample
stepped on). Each function takes the :class:`offboard.daemon.DaemonCore` first.
"""

from __future__ import annotations

import math

from . import daemon_autopilot, frames
from .control import RbfNetwork
from .exit_codes import ExitCode
from .link import OffboardState
from .phases import PHASE_CODES, Phase
from .setpoint import SetpointError, attitude_target_frame, encode_attitude_target, idle_attitude_target
from .takeoff import descent_duration_s, takeoff_reference, transition_reference
from .trajectory import hover, offset

# columns of the per-sample trace (one row per position sample stepped on)
TRACE_FIELDS = ("recv_s", "time_boot_ms", "phase", "dt_s",
                "pos_e_m", "pos_n_m", "pos_u_m", "vel_e_m_s", "vel_n_m_s", "vel_u_m_s",
                "roll_rad", "pitch_rad", "yaw_rad",
                "ref_e_m", "ref_n_m", "ref_u_m", "ref_ve_m_s", "ref_vn_m_s", "ref_vu_m_s",
                "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad", "cmd_thrust_n", "thrust_norm",
                "q_w", "q_x", "q_y", "q_z", "s_x", "s_y", "s_z", "nn_x", "nn_y", "nn_z",
                "saturated", "adapt", "w_norm")


def _finite(vals) -> bool:
    return all(math.isfinite(v) for v in vals)


def on_attitude(core, m) -> None:
    q = (m.q1, m.q2, m.q3, m.q4)
    if not _finite(q):
        return
    n = math.sqrt(sum(c * c for c in q))
    if not 0.5 < n < 1.5:
        return
    q = tuple(c / n for c in q)
    tb = int(m.time_boot_ms)
    if core.att_tb is not None and tb < core.att_tb:
        return
    core.att_tb = tb
    core.att_euler = frames.paper_euler_from_q_ned_frd(q)


def on_position(core, m, now: float) -> None:
    core.samples += 1
    tb = int(m.time_boot_ms)
    last = core.last_pos_tb
    if last is not None and tb <= last:
        core.samples_stale += 1
        return
    vals = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
    if not _finite(vals):
        core.samples_nonfinite += 1
        core.fresh_samples = 0
        return
    if core.att_tb is None or abs(tb - core.att_tb) > core.d.attitude_max_age_s * 1000.0:
        core.samples_no_attitude += 1
        core.fresh_samples = 0
        return
    core.last_pos_tb = tb
    core.last_fresh_at = now
    d = core.d
    gap = (tb - last) / 1000.0 if last is not None else 1.0 / core.rate_hz
    dt = min(max(gap, d.dt_min_s), d.dt_max_s)
    if dt != gap:
        core.dt_clamped += 1
    core.fresh_samples = core.fresh_samples + 1 if gap <= d.dt_max_s else 1
    pos = frames.ned_to_enu((m.x, m.y, m.z))
    vel = frames.ned_to_enu((m.vx, m.vy, m.vz))
    ph = core.phase
    if ph is Phase.WAIT_TELEMETRY:
        core.streaming = True
        if core.fresh_samples >= d.telemetry_ready_samples and not core.intervals_pending:
            core._set_phase(Phase.PRIME, now)
            core._set_deadline(now + d.telemetry_timeout_s,
                               f"the setpoint stream could not run {d.prime_vehicle_s:g} s "
                               f"(vehicle time) within {d.telemetry_timeout_s:g} s", ExitCode.FAILED)
    if ph in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND):
        fly(core, tb, now, pos, vel, dt)
    elif ph is Phase.LAND:
        if core.streaming:
            hold(core, tb, now, pos, vel, dt)
    elif core.streaming and ph in (Phase.WAIT_TELEMETRY, Phase.PRIME, Phase.REQUEST_OFFBOARD, Phase.ARM):
        idle(core, tb, now, pos, vel, dt)
        if ph is Phase.ARM and core.arm_retry_tb is not None and tb >= core.arm_retry_tb:
            core._schedule(None)                   # the refused arming's retry, vehicle time
            daemon_autopilot.arm(core, now)
    if core.phase is Phase.PRIME and core.osm.state is OffboardState.PRIMED:
        core._set_phase(Phase.REQUEST_OFFBOARD, now)
        daemon_autopilot.request_offboard(core, now)


def idle(core, tb: int, now: float, pos, vel, dt: float) -> None:
    core.control.law_state = core.control.law.initial_state()
    core.airborne = False
    sp = idle_attitude_target(core.att_euler[2])
    send_setpoint(core, sp, tb, now, pos, vel, None, None, None, dt)


def hold(core, tb, now, pos, vel, dt) -> None:
    if core._hold_sampler is None:
        r = core.last_ref
        p = r.pos_enu_m if r is not None else pos
        core._hold_sampler = hover(p, r.yaw_rad if r is not None else core.att_euler[2])
    if core.session.armed is False:
        idle(core, tb, now, pos, vel, dt)
        return
    step_law(core, core._hold_sampler, 0, tb, now, pos, vel, dt, adapt=False)


def fly(core, tb: int, now: float, pos, vel, dt: float) -> None:
    d = core.d
    if core.takeoff_tb is None:
        core.takeoff_tb = tb
        core.origin_enu = o = pos
        core.track_t0_tb = tb + int(round(d.takeoff_vehicle_s * 1000.0))
        core.track_ref = offset(core.traj, o, 0.0)
        # the climb ends where the track starts: the trajectory's start, moved to the take-off point
        core.takeoff_ref = takeoff_reference(o, core.att_euler[2], core.track_ref(0.0),
                                             d.takeoff_vehicle_s)
        core._emit(now, "takeoff", f"take-off point ENU ({o[0]:.3f}, {o[1]:.3f}, {o[2]:.3f}) m, "
                   f"time_boot_ms {tb}")
    if core.phase is Phase.TAKEOFF and tb >= core.track_t0_tb:
        core._set_phase(Phase.TRACK, now)
    if core.phase is Phase.TRACK:
        t = (tb - core.track_t0_tb) / 1000.0
        if t >= d.track_vehicle_s:
            end = core.track_ref(d.track_vehicle_s)
            h_end = end.pos_enu_m[2] - core.origin_enu[2]
            if d.descend_height_m is not None and h_end > d.descend_height_m + 0.5:
                z1 = core.origin_enu[2] + d.descend_height_m
                target = end._replace(pos_enu_m=(end.pos_enu_m[0], end.pos_enu_m[1], z1),
                                      vel_enu_m_s=(0.0, 0.0, 0.0), acc_enu_m_s2=(0.0, 0.0, 0.0),
                                      yaw_rate_rad_s=0.0)
                T = descent_duration_s(h_end - d.descend_height_m, d.descend_speed_m_s)
                core.descent_ref = transition_reference(end, target, T)
                core.descent_t0_tb = core.track_t0_tb + int(round(d.track_vehicle_s * 1000.0))
                core.descent_end_tb = core.descent_t0_tb + int(round(T * 1000.0))
                core._set_phase(Phase.DESCEND, now)
                core._emit(now, "descend", f"descending {h_end - d.descend_height_m:.1f} m in "
                           f"OFFBOARD over {T:.1f} s before NAV_LAND")
            else:
                _land(core, tb, now, pos, vel, dt)
                return
    if core.phase is Phase.DESCEND:
        if tb >= core.descent_end_tb:
            core.last_ref = core.descent_ref(1e9)
            _land(core, tb, now, pos, vel, dt)
            return
        ref_fn, t0_tb = core.descent_ref, core.descent_t0_tb
    elif core.phase is Phase.TRACK:
        ref_fn, t0_tb = core.track_ref, core.track_t0_tb
    else:
        ref_fn, t0_tb = core.takeoff_ref, core.takeoff_tb
    # safety around the take-off point
    o = core.origin_enu
    h = pos[2] - o[2]
    r = math.hypot(pos[0] - o[0], pos[1] - o[1])
    s = core.cfg.safety
    if h > s.max_altitude_m or r > s.geofence_radius_m:
        what = (f"height {h:.2f} m above take-off > max_altitude_m {s.max_altitude_m:g}"
                if h > s.max_altitude_m else
                f"{r:.2f} m from take-off > geofence_radius_m {s.geofence_radius_m:g}")
        core._failsafe(now, s.breach_action, ExitCode.BREACH, f"safety breach: {what}")
        return
    if not core.airborne and h > d.ground_height_m:
        core.airborne = True
        core._emit(now, "takeoff", f"airborne (height {h:.2f} m)")
    step_law(core, ref_fn, t0_tb, tb, now, pos, vel, dt, adapt=core.airborne)


def _land(core, tb, now, pos, vel, dt) -> None:
    """The flight is done: NAV_LAND, and the hover hold on this sample if the stream goes on."""
    core._begin_land(now)
    if core.streaming:
        hold(core, tb, now, pos, vel, dt)


def step_law(core, ref_fn, t0_tb, tb, now, pos, vel, dt, adapt: bool) -> None:
    """One control step (daemon_control.py) on the sample at ``tb``, traced at ``tb``."""
    ref, vel_rep, cmd, diag = core.control.step(ref_fn, t0_tb, tb, pos, vel, dt, adapt, core.airborne,
                                                core.origin_enu, core.att_euler[2])
    core.last_ref = ref
    try:
        sp = encode_attitude_target(cmd, core.cfg.vehicle, yaw_rate_feedforward=core.d.yaw_rate_feedforward)
    except SetpointError as exc:
        core.setpoints_refused += 1
        if core.setpoints_refused <= 10:
            core._emit(now, "error", f"setpoint refused (not sent): {exc}")
        return
    send_setpoint(core, sp, tb, now, pos, vel_rep, ref, cmd, diag, dt, adapt)


def send_setpoint(core, sp, tb, now, pos, vel, ref, cmd, diag, dt, adapt=False) -> None:
    if not core.streaming:
        return
    core.session.send_frame(attitude_target_frame(core._sp_encoder, sp, tb,
                                                  core.session.target_system, 1))
    core.setpoints_sent += 1
    if core.osm.state not in (OffboardState.LOST, OffboardState.RELEASED):
        core.osm.setpoint_sent(tb / 1000.0)
    ts1 = core.control.timesync_due(tb)
    if ts1 is not None:
        core.session.send(core.codec.mav.timesync_encode(0, ts1))
    # the weight norm, not the weights: the trace must not keep every step's weights alive
    w = core.control.law_state[0]
    if w is not core._norm_of:
        core._norm_of, core._w_norm = w, RbfNetwork.norm(w)
    # the raw (immutable) pieces; trace_row() flattens them (after the flight, or in the
    # trace writer's chunks)
    ph = PHASE_CODES[core.phase]
    if core.phase is Phase.TRACK:
        core.track_last_tb = tb
    entry = (now, tb, ph, dt, pos, vel, core.att_euler, ref, cmd, sp, diag, core._w_norm, adapt)
    core.trace_phase = ph
    core.trace_len += 1
    if core.trace_writer is not None:
        core.trace_writer.add(entry)
    else:
        core.trace.append(entry)


_NAN3 = (math.nan,) * 3


def trace_row(entry: tuple) -> tuple:
    """One trace entry (as DaemonCore keeps it) as a flat row of TRACE_FIELDS."""
    now, tb, ph, dt, pos, vel, e, ref, cmd, sp, diag, w_norm, adapt = entry
    rp = ref.pos_enu_m if ref is not None else _NAN3
    rv = ref.vel_enu_m_s if ref is not None else _NAN3
    c = tuple(cmd[:4]) if cmd is not None else (0.0, 0.0, e[2], 0.0)
    if diag is not None:
        s, nn, sat, wn = diag.s, diag.nn_out, diag.saturated, w_norm
    else:
        s, nn, sat, wn = _NAN3, _NAN3, False, 0.0
    return ((now, tb, ph, dt) + tuple(pos) + tuple(vel) + tuple(e) + tuple(rp)
            + tuple(rv) + c + (sp.thrust_norm,) + tuple(sp.q_ned_frd) + tuple(s)
            + tuple(nn) + (int(bool(sat)), int(bool(adapt)), wn))
