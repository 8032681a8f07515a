"""The daemon's exchange with the autopilot, apart from the setpoint stream: its link
supervised (the first heartbeat, which must be a PX4's, then the telemetry streams asked for;
OFFBOARD confirmed or taken away by the heartbeat's custom_mode; the heartbeat lost, waited
for, regained; what the codec dropped of an autopilot that does not sign) and the commands
with what their verdicts mean (the stream intervals one after the other; the OFFBOARD request,
DO_SET_MODE retried with back-off when refused; the arming, retried while refused until a
deadline, or an operator's; the fall-backs when NAV_LAND or RTL is refused). Each function
takes the :class:`offboard.daemon.DaemonCore` first; the phase machine there calls them.
"""

from __future__ import annotations

import functools
import math

from . import px4_modes
from .exit_codes import ExitCode
from .link import CommandResult, HeartbeatSeen, LinkLost, OffboardState
from .phases import Phase

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511

COMMAND_NAMES = {20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 176: "DO_SET_MODE",
                 400: "COMPONENT_ARM_DISARM", 511: "SET_MESSAGE_INTERVAL"}
MSG_ATTITUDE_QUATERNION = 31
MSG_LOCAL_POSITION_NED = 32


# ------------------------------------------------------------------ the link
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
            next_interval(core, now)
            core._set_deadline(now + core.d.telemetry_timeout_s,
                               f"no fresh, finite LOCAL_POSITION_NED and ATTITUDE_QUATERNION "
                               f"({core.d.telemetry_ready_samples} samples) within "
                               f"{core.d.telemetry_timeout_s:g} s", ExitCode.FAILED)
    before = core.osm.state
    state = core.osm.on_mode(ev.mode)
    if state is OffboardState.ACTIVE and before is OffboardState.REQUESTED:
        core._emit(now, "offboard", "OFFBOARD confirmed by heartbeat")
        if core.phase is Phase.REQUEST_OFFBOARD:
            start_arm(core, now)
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
    if core.d.reconnect_timeout_s > 0 and core.phase is not Phase.WAIT_HEARTBEAT:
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


# ------------------------------------------------------------------ commands, verdicts
def next_interval(core, now: float) -> None:
    if core.intervals_pending:
        mid, iv = core.intervals_pending[0]
        core._command(now, MAV_CMD_SET_MESSAGE_INTERVAL, [mid, iv, 0, 0, 0, 0, 0])


def on_command_result(core, ev: CommandResult, now: float) -> None:
    name = COMMAND_NAMES.get(ev.command, str(ev.command))
    txt = (f"{name}: {ev.result_name}" + (f" (ACKs {list(ev.acks)})" if len(ev.acks) > 1 else "")
           + (f" after {ev.attempts} attempts" if ev.attempts > 1 else ""))
    core._emit(now, "ack", txt)
    c = ev.command
    if c == MAV_CMD_SET_MESSAGE_INTERVAL:
        if core.intervals_pending:
            mid, _ = core.intervals_pending.pop(0)
            if not ev.accepted:
                core._emit(now, "warning", f"SET_MESSAGE_INTERVAL({mid}) {ev.result_name}: "
                           f"going on with the vehicle's own rate")
        next_interval(core, now)
    elif c == MAV_CMD_DO_SET_MODE:
        if core.phase is Phase.REQUEST_OFFBOARD:
            if ev.accepted:
                core._set_deadline(now + core.d.confirm_timeout_s,
                                   f"OFFBOARD was ACCEPTED but no heartbeat showed it within "
                                   f"{core.d.confirm_timeout_s:g} s", ExitCode.FAILED)
            else:
                offboard_refused(core, now, ev)
        elif core.phase is Phase.FAILSAFE and not ev.accepted:
            core._emit(now, "error", f"failsafe mode change refused: {ev.result_name}")
    elif c == MAV_CMD_COMPONENT_ARM_DISARM:
        if core.phase is Phase.ARM:
            if ev.accepted:
                # go by the ACK (the heartbeat is 1 Hz), confirm with the heartbeat
                confirmed = bool(core.session.armed)
                core._start_takeoff(now)
                if not confirmed:
                    core._set_deadline(now + core.d.confirm_timeout_s,
                                       f"arming was ACCEPTED but no heartbeat showed it within "
                                       f"{core.d.confirm_timeout_s:g} s", ExitCode.FAILED)
            else:
                arm_refused(core, now, ev)
    elif c in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH):
        if not ev.accepted and core.phase in (Phase.LAND, Phase.FAILSAFE):
            if c == MAV_CMD_NAV_LAND:
                core._emit(now, "warning", f"NAV_LAND {ev.result_name}: trying DO_SET_MODE AUTO.LAND")
                core._set_mode(now, px4_modes.LAND)
            else:
                core._emit(now, "warning", f"RTL {ev.result_name}: trying NAV_LAND")
                core._command(now, MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan])


def _why(core, ev: CommandResult) -> str:
    s = ev.result_name
    if core.last_statustext:
        s += f"; autopilot said: {core.last_statustext!r}"
    return s


def request_offboard(core, now: float) -> None:
    if core.done or core.phase is not Phase.REQUEST_OFFBOARD:
        return
    core.offboard_attempt += 1
    core.osm.request(now)
    core.last_statustext = None
    core._emit(now, "offboard", f"requesting OFFBOARD (attempt {core.offboard_attempt})")
    core._set_mode(now, px4_modes.OFFBOARD)
    # the ACK transaction has its own retries; this bounds the whole attempt
    total = core.d.command_timeout_s * sum(core.d.command_backoff ** i for i in range(core.d.command_retries + 1))
    core._set_deadline(now + total + core.d.mode_ack_window_s + core.d.confirm_timeout_s,
                       "OFFBOARD request got no verdict", ExitCode.FAILED)


def offboard_refused(core, now: float, ev: CommandResult) -> None:
    core.osm.refused()
    why = _why(core, ev)
    if ev.result is None or core.offboard_attempt >= core.d.offboard_attempts:
        core._finish(now, ExitCode.REFUSED if ev.result is not None else ExitCode.FAILED,
                     f"OFFBOARD refused after {core.offboard_attempt} attempts: {why}")
        return
    wait = core.d.offboard_retry_s * 2 ** (core.offboard_attempt - 1)
    core._emit(now, "warning", f"OFFBOARD refused ({why}); retrying in {wait:g} s")
    core._set_deadline(None)
    core._schedule(now + wait, functools.partial(request_offboard, core))


def start_arm(core, now: float) -> None:
    core._set_phase(Phase.ARM, now)
    if core.session.armed:
        core._start_takeoff(now)
        return
    if not core.d.arm:
        core._emit(now, "arm", "waiting for an operator to arm (--no-arm)")
        core._set_deadline(now + core.d.operator_arm_timeout_s,
                           f"nobody armed the vehicle within {core.d.operator_arm_timeout_s:g} s",
                           ExitCode.FAILED)
        return
    core.arm_deadline = now + core.d.arm_timeout_s
    core._set_deadline(None)
    arm(core, now)


def arm(core, now: float) -> None:
    if core.done or core.phase is not Phase.ARM:
        return
    core.arm_attempts += 1
    core.arm_retry_tb = None
    core.last_statustext = None
    core._command(now, MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0])


def arm_refused(core, now: float, ev: CommandResult) -> None:
    why = _why(core, ev)
    if now + core.d.arm_retry_s > core.arm_deadline:
        core._finish(now, ExitCode.REFUSED,
                     f"arming refused until the {core.d.arm_timeout_s:g} s deadline "
                     f"({core.arm_attempts} attempts): {why}")
        return
    core._emit(now, "warning", f"arming refused ({why}); retrying in {core.d.arm_retry_s:g} s")
    # the retry comes after arm_retry_s of vehicle time (the next position sample stamped that
    # much later: daemon_flight.on_position), as the priming does: the refusal is the vehicle's
    # (its estimator settling), so a simulator run faster than real time, or in lockstep, is
    # retried at the same moment of its flight; on a real vehicle the two clocks agree. The
    # timer on the daemon's clock stays, for a vehicle whose telemetry stops.
    if core.last_pos_tb is not None:
        core.arm_retry_tb = core.last_pos_tb + int(round(core.d.arm_retry_s * 1000.0))
    core._schedule(now + core.d.arm_retry_s, functools.partial(arm, core))
