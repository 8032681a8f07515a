"""The daemon's supervision of its link to the autopilot: the first heartbeat (it must be a
PX4; then the telemetry streams are asked for), OFFBOARD confirmed or taken away by the
heartbeat's custom_mode, the heartbeat lost (wait for it, or stop) and regained, and what
the codec dropped of an autopilot that does not sign. Each function takes the
:class:`offboard.daemon.DaemonCore` first.
"""

from __future__ import annotations

from . import daemon_commands, px4_modes
from .exit_codes import ExitCode
from .link import HeartbeatSeen, LinkLost, OffboardState
from .phases import Phase

MSG_ATTITUDE_QUATERNION = 31
MSG_LOCAL_POSITION_NED = 32


def mode_name(mode) -> str:
    return "UNKNOWN" if mode is None else mode.name


def on_heartbeat(core, ev: HeartbeatSeen, now: float) -> None:
    if ev.first:
        if ev.autopilot != px4_modes.MAV_AUTOPILOT_PX4:
            core._finish(now, ExitCode.FAILED, f"system {ev.sysid} component {ev.compid} is not "
                         f"a PX4 (HEARTBEAT.autopilot = {ev.autopilot}, expected 12)")
            return
        core._emit(now, "link", f"PX4 system {ev.sysid} in {mode_name(ev.mode)}, "
                   f"{'armed' if ev.armed else 'disarmed'}, system_status {ev.system_status}")
        if core.phase is Phase.WAIT_HEARTBEAT:
            core._set_phase(Phase.WAIT_TELEMETRY, now)
            iv = round(1e6 / core.rate_hz)
            iv_att = round(1e6 / core.d.attitude_rate_hz)
            core.intervals_pending = [(MSG_LOCAL_POSITION_NED, iv), (MSG_ATTITUDE_QUATERNION, iv_att)] + [
                (mid, -1) for mid in core.d.stop_streams
                if mid not in (MSG_LOCAL_POSITION_NED, MSG_ATTITUDE_QUATERNION, 0, 77, 253)]
            daemon_commands.next_interval(core, now)
            core._set_deadline(now + core.d.telemetry_timeout_s,
                               f"no fresh, finite LOCAL_POSITION_NED and ATTITUDE_QUATERNION "
                               f"({core.d.telemetry_ready_samples} samples) within "
                               f"{core.d.telemetry_timeout_s:g} s", ExitCode.FAILED)
    before = core.osm.state
    state = core.osm.on_mode(ev.mode)
    if state is OffboardState.ACTIVE and before is OffboardState.REQUESTED:
        core._emit(now, "offboard", "OFFBOARD confirmed by heartbeat")
        if core.phase is Phase.REQUEST_OFFBOARD:
            daemon_commands.start_arm(core, now)
    elif state is OffboardState.LOST and before is OffboardState.ACTIVE:
        core.streaming = False
        core._finish(now, ExitCode.MODE_TAKEN,
                     f"the vehicle left OFFBOARD for {mode_name(ev.mode)} without our request: "
                     f"stopped commanding (phase {core.phase.value})")
    if core.phase is Phase.FAILSAFE and core.failsafe_action == "hold" and ev.mode == px4_modes.HOLD:
        core._finish(now, core.failsafe_code, f"{core.reason_pending}; vehicle in AUTO.LOITER")


def on_link_lost(core, ev: LinkLost, now: float) -> None:
    core.streaming = False
    msg = (f"autopilot heartbeat lost (none for {ev.silent_s:.1f} s) in phase {core.phase.value}: "
           f"stopped streaming")
    if core.d.reconnect_timeout_s > 0 and core.phase not in (Phase.WAIT_HEARTBEAT,):
        core._emit(now, "error", msg + f"; waiting {core.d.reconnect_timeout_s:g} s for it")
        core.osm.stop()
        core.failsafe_code = ExitCode.LINK_LOST
        core.reason_pending = msg
        core.phase = Phase.FAILSAFE
        core.failsafe_action = "none"
        core._set_deadline(now + core.d.reconnect_timeout_s, msg + "; it did not come back",
                           ExitCode.LINK_LOST)
        return
    core._finish(now, ExitCode.LINK_LOST, msg)


def on_link_regained(core, now: float) -> None:
    core._emit(now, "link", "autopilot heartbeat is back (not commanding)")
    if core.phase is Phase.FAILSAFE and core.failsafe_action == "none":
        # the vehicle's own failsafe has it; wait for its disarm, then report the loss
        core.reason_pending += "; link regained"
        if not core.session.armed:
            core._finish(now, core.failsafe_code, core.reason_pending + ", vehicle disarmed")
        else:
            core._set_deadline(now + core.d.land_timeout_s,
                               core.reason_pending + f"; no disarm within {core.d.land_timeout_s:g} s",
                               core.failsafe_code)


def unsigned_heartbeats_note(core) -> str:
    """What the codec dropped of an autopilot that does not sign (signing required)."""
    hb = core.codec.counters.unsigned_heartbeats
    if not hb:
        return ""
    parts = [f"{n} unsigned heartbeat{'s' if n != 1 else ''} from system {sysid}"
             for sysid, n in sorted(hb.items())]
    were = "were" if len(parts) > 1 or next(iter(hb.values())) != 1 else "was"
    return (f"; {' and '.join(parts)} {were} dropped because signing is required "
            f"(--signing-key): the autopilot does not sign (install the key on it with "
            f"offboard setup-signing, or fly without --signing-key)")
