"""The companion-computer daemon, sans-I/O: its decisions depend only on the datagrams passed
in, the times they were received and the timers it asks for.

    core = DaemonCore(cfg)
    send(core.start(now))
    send(core.on_datagram(data, now))     # every received datagram
    send(core.on_timer(now))              # at core.next_deadline()
    send(core.request_stop(now, "SIGINT"))
    core.done, core.exit_code, core.reason

Phases (each with a timeout and a clear message when it fails):

    WAIT_HEARTBEAT  the autopilot's heartbeat (component 1); it must be a PX4 (autopilot 12)
    WAIT_TELEMETRY  SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED and ATTITUDE_QUATERNION at the
                    loop rate; N consecutive fresh, finite samples; setpoints stream from here
    PRIME           keep streaming (level, zero thrust) for prime_vehicle_s
    REQUEST_OFFBOARD DO_SET_MODE(1, 6, 0): last ACK in a window is the verdict, retried with
                    back-off when refused, confirmed by the heartbeat's custom_mode
    ARM             COMPONENT_ARM_DISARM(1), retried while refused (PX4 refuses for a while
                    after boot) until a deadline; or, with arm: false, wait for an operator
    TAKEOFF         quintic climb from the take-off point to the trajectory's start
    TRACK           the trajectory, relative to the take-off point, for track_vehicle_s
    LAND            MAV_CMD_NAV_LAND, then wait for the disarm -> exit 0
    FAILSAFE        after a signal or a breach: the configured action, no more setpoints,
                    wait for the disarm (or the mode), exit non-zero

The position law steps once per new LOCAL_POSITION_NED sample; dt is the difference of the
samples' time_boot_ms, clamped to [dt_min_s, dt_max_s]; a sample that is not newer than the
last, non-finite, or without an attitude of the same age is not stepped on (and gets no
setpoint). Every setpoint carries the time_boot_ms of the sample it was computed from. On
the ground (below ground_height_m above take-off, or before take-off) adaptation is frozen
and the law state reset.
"""

from __future__ import annotations

import enum
import math
import statistics
from collections import deque
from typing import Callable, Optional

from . import frames, px4_modes
from .control import RbfNetwork, build_position_law
from .exit_codes import ExitCode  # noqa: F401  (re-exported: the flight's exit codes)
from .control.attitude import lowpass_roll_pitch
from .control import drift_kf
from .control.predict import active_accel, observe_bias, predict, thrust_accel
from .link import (Armed, CommandResult, Disarmed, HeartbeatSeen, LinkLost, LinkRegained,
                   MavlinkSession, Message, ModeChanged, OffboardState, OffboardStateMachine,
                   SessionConfig, StatusText)
from .link.events import result_name
from .link.session import SESSION_MESSAGE_IDS
from .setpoint import SetpointError, attitude_target_frame, encode_attitude_target, idle_attitude_target
from .takeoff import descent_duration_s, takeoff_reference, transition_reference
from .trajectory import hover, make_trajectory, offset
from .transport.codec import MavCodec
from .transport.fastframe import AttitudeTargetEncoder

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_ATTITUDE_QUATERNION = 31
MSG_LOCAL_POSITION_NED = 32
MSG_EXTENDED_SYS_STATE = 245
MSG_TIMESYNC = 111
# the messages the daemon reads; the codec checks and counts every other frame without
# building a pymavlink object for it (a message read in _on_event must be listed here)
DAEMON_MESSAGE_IDS = SESSION_MESSAGE_IDS | {MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED,
                                            MSG_EXTENDED_SYS_STATE, MSG_TIMESYNC}
TELEMETRY_LOST_S = 1.0          # in flight, no fresh sample this long (daemon clock) -> failsafe

COMMAND_NAMES = {20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 176: "DO_SET_MODE",
                 400: "COMPONENT_ARM_DISARM", 511: "SET_MESSAGE_INTERVAL"}


class Phase(enum.Enum):
    WAIT_HEARTBEAT = "wait_heartbeat"
    WAIT_TELEMETRY = "wait_telemetry"
    PRIME = "prime"
    REQUEST_OFFBOARD = "request_offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    TRACK = "track"
    DESCEND = "descend"
    LAND = "land"
    FAILSAFE = "failsafe"
    DONE = "done"


PHASE_CODES = {p: i for i, p in enumerate(Phase)}
_TRACK_CODE = PHASE_CODES[Phase.TRACK]
_TELEMETRY_WATCHED = (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND)   # TELEMETRY_LOST_S applies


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


class DaemonCore:
    def __init__(self, cfg, *, codec: Optional[MavCodec] = None,
                 log: Optional[Callable[[float, str, str], None]] = None,
                 trace_writer=None):
        self.cfg = cfg
        d = cfg.daemon
        self.d = d
        self.codec = codec or MavCodec(d.source_system, d.source_component)
        self.codec.decode_ids = DAEMON_MESSAGE_IDS
        self._sp_encoder = AttitudeTargetEncoder(self.codec)
        self.session = MavlinkSession(self.codec, SessionConfig(
            target_system=d.target_system, target_component=1, link_lost_s=d.link_lost_s))
        self.mav = self.codec.mav
        self.osm = OffboardStateMachine(d.prime_vehicle_s)
        self.law = build_position_law("ann-tsmc", cfg.position_controller, cfg.vehicle, cfg.baselines)
        self.law_state = self.law.initial_state()
        self.rate_hz = cfg.position_controller.rate_hz
        self.traj = make_trajectory(cfg.scenario.trajectory)
        self._log_cb = log
        self.log: list[tuple[float, str, str]] = []
        self.phase = Phase.WAIT_HEARTBEAT
        self.phase_times: dict[str, float] = {}
        self.done = False
        self.exit_code: Optional[int] = None
        self.reason = ""
        self._deadline: Optional[float] = None
        self._deadline_msg = ""
        self._action_at: Optional[float] = None     # a scheduled retry
        self._action: Optional[Callable[[float], None]] = None
        self.started_at: Optional[float] = None
        # telemetry
        self.last_pos_tb: Optional[int] = None
        self.att_tb: Optional[int] = None
        self.att_euler: Optional[tuple] = None
        self.fresh_samples = 0
        self.last_fresh_at: Optional[float] = None
        self.landed_state: Optional[int] = None
        # flight
        self.streaming = False
        self.origin_enu: Optional[tuple] = None
        self.takeoff_tb: Optional[int] = None
        self.takeoff_ref = None
        self.track_t0_tb: Optional[int] = None
        self.track_ref = None
        self.track_last_tb: Optional[int] = None   # the last sample stepped on in TRACK
        self._hold_sampler = None       # where LAND holds the stream: the same sample at any time
        self.descent_ref = None
        self.descent_t0_tb: Optional[int] = None
        self.descent_end_tb: Optional[int] = None
        self.airborne = False
        self.last_ref = None
        self.last_statustext: Optional[str] = None
        self.offboard_attempt = 0
        self.arm_deadline: Optional[float] = None
        self.arm_attempts = 0
        self.failsafe_code: Optional[int] = None
        self.failsafe_action: Optional[str] = None
        self.intervals_pending: list[int] = []
        self.reason_pending = ""
        self.stop_requests: list[tuple[float, str]] = []   # (now, why) of request_stop (replay)
        # the loop delay (TIMESYNC) and the commands in flight, for the predictor
        self._k_over_m = tuple(k / cfg.vehicle.mass_kg for k in cfg.vehicle.drag_lin_n_s_m)
        self._mass_g = (cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2)
        self._accels: deque = deque(maxlen=int(math.ceil((d.delay_max_s + d.inner_loop_delay_s)
                                                         / d.dt_min_s)) + 2)
        self._ts_pending: deque = deque(maxlen=8)
        self._delays_ms: deque = deque(maxlen=5)
        self.delay_ms = 0.0              # the median of the last replies, vehicle time
        self._inner_ms = d.inner_loop_delay_s * 1000.0   # the autopilot's attitude lag
        self._bias_w = d.predictor_bias_rad_s
        self._v_model = None             # the bias observer's velocity, and its bias estimate
        self._bias = (0.0, 0.0, 0.0)
        self._att_f = None               # the low-passed (roll, pitch) sent
        self._pobs_w = d.position_observer_rad_s
        self._pobs = None                # the position observer's (p, v, b)
        self._kf_gains = drift_kf.daemon_gains(d.estimator_model, self._k_over_m, cfg.position_controller.rate_hz)
        self._kf = None                  # the drift filter's state (daemon.estimator_model)
        self._next_timesync_tb: Optional[float] = None
        self.timesync_sent = 0
        self.timesync_replies = 0
        self.timesync_rejected = 0
        # records: the trace in memory (self.trace), or handed row by row to trace_writer
        # (``add(entry)``; offboard.records.TraceWriter streams it to disk, trace.csv at the end)
        self.trace: list[tuple] = []
        self.trace_writer = trace_writer
        self.trace_len = 0
        self.trace_phase = -1       # the phase code of the last trace entry
        self._norm_of = None        # the weights whose norm is _w_norm
        self._w_norm = 0.0
        self.setpoints_sent = 0
        self.setpoints_refused = 0
        self.samples = 0
        self.samples_stale = 0
        self.samples_nonfinite = 0
        self.samples_no_attitude = 0
        self.dt_clamped = 0

    # ================================================================== public API
    def start(self, now: float) -> list[bytes]:
        self.started_at = now
        self._set_phase(Phase.WAIT_HEARTBEAT, now)
        self._set_deadline(now + self.d.heartbeat_timeout_s,
                           f"no heartbeat from an autopilot (component 1) within "
                           f"{self.d.heartbeat_timeout_s:g} s", ExitCode.FAILED)
        return self._flush(now)

    def on_datagram(self, data: bytes, now: float) -> list[bytes]:
        if not self.done:
            for ev in self.session.receive_datagram(data, now):
                self._on_event(ev, now)
                if self.done:
                    break
        dl = self.next_deadline()
        if dl is not None and dl <= now:
            return self.on_timer(now)
        return self._flush(now)

    def on_timer(self, now: float) -> list[bytes]:
        if not self.done:
            for ev in self.session.handle_timer(now):
                self._on_event(ev, now)
                if self.done:
                    break
        if not self.done:
            self._check_timers(now)
        return self._flush(now)

    def next_deadline(self) -> Optional[float]:
        if self.done:
            return None
        # the earliest of the timers that are set (asked for ~3 times per datagram: no lists)
        t = self.session.next_deadline()
        for u in (self._deadline, self._action_at):
            if u is not None and (t is None or u < t):
                t = u
        if self.last_fresh_at is not None and self.phase in _TELEMETRY_WATCHED:
            u = self.last_fresh_at + TELEMETRY_LOST_S
            if t is None or u < t:
                t = u
        return t

    def request_stop(self, now: float, why: str = "signal") -> list[bytes]:
        """SIGINT/SIGTERM (or an operator's stop): in flight, the configured action, then
        wait for the disarm; otherwise stop at once. A second request stops at once."""
        if self.done:
            return []
        self.stop_requests.append((now, why))
        in_flight = self.session.armed and self.phase in (Phase.ARM, Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND, Phase.LAND)
        if self.phase is Phase.FAILSAFE or not in_flight:
            self._finish(now, ExitCode.SIGNAL, f"{why}: stopped in phase {self.phase.value}"
                         + (" (vehicle armed, not waiting for the disarm)" if self.session.armed else ""))
        else:
            self._failsafe(now, self.cfg.safety.signal_action, ExitCode.SIGNAL, f"{why} received")
        return self._flush(now)

    # ================================================================== internals
    def _emit(self, now: float, level: str, text: str) -> None:
        self.log.append((now, level, text))
        if self._log_cb is not None:
            self._log_cb(now, level, text)

    def _set_phase(self, phase: Phase, now: float) -> None:
        self.phase = phase
        self.phase_times.setdefault(phase.value, now)
        self._emit(now, "phase", phase.value)

    def _set_deadline(self, t: Optional[float], msg: str = "", code: int = ExitCode.FAILED) -> None:
        self._deadline = t
        self._deadline_msg = msg
        self._deadline_code = code

    def _schedule(self, t: Optional[float], action=None) -> None:
        self._action_at = t
        self._action = action

    def _finish(self, now: float, code: int, reason: str) -> None:
        if self.done:
            return
        self.streaming = False
        self.done = True
        self.exit_code = int(code)
        self.reason = reason
        self._set_deadline(None)
        self._schedule(None)
        self._emit(now, "done" if code == 0 else "error", f"exit {int(code)}: {reason}")
        self.phase = Phase.DONE
        self.phase_times.setdefault(Phase.DONE.value, now)

    def _unsigned_heartbeats_note(self) -> str:
        """What the codec dropped of an autopilot that does not sign (signing required)."""
        hb = self.codec.counters.unsigned_heartbeats
        if not hb:
            return ""
        parts = [f"{n} unsigned heartbeat{'s' if n != 1 else ''} from system {sysid}"
                 for sysid, n in sorted(hb.items())]
        were = "were" if len(parts) > 1 or next(iter(hb.values())) != 1 else "was"
        return (f"; {' and '.join(parts)} {were} dropped because signing is required "
                f"(--signing-key): the autopilot does not sign (install the key on it with "
                f"offboard setup-signing, or fly without --signing-key)")

    def _check_timers(self, now: float) -> None:
        if self._action_at is not None and now >= self._action_at:
            action = self._action
            self._schedule(None)
            if action is not None:
                action(now)
        if self.done:
            return
        if self._deadline is not None and now >= self._deadline:
            msg, code = self._deadline_msg, self._deadline_code
            if self.last_statustext and code in (ExitCode.REFUSED, ExitCode.FAILED):
                msg += f" (last STATUSTEXT: {self.last_statustext!r})"
            if self.phase is Phase.WAIT_HEARTBEAT:
                msg += self._unsigned_heartbeats_note()
            if self.phase in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND):
                self._failsafe(now, "land", code, msg)
            else:
                self._finish(now, code, msg)
            return
        if (self.phase in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND) and self.last_fresh_at is not None
                and now >= self.last_fresh_at + TELEMETRY_LOST_S):   # as next_deadline (no rounding gap)
            self._failsafe(now, "land", ExitCode.FAILED,
                           f"no fresh position sample for {TELEMETRY_LOST_S:g} s in flight")

    def _flush(self, now: float) -> list[bytes]:
        return self.session.datagrams_to_send(now)

    def _command(self, now: float, command: int, params, window: float = 0.0) -> None:
        self.session.send_command(command, params, now, timeout_s=self.d.command_timeout_s,
                                  retries=self.d.command_retries, backoff=self.d.command_backoff,
                                  verdict_window_s=window)

    def _set_mode(self, now: float, mode: px4_modes.Px4Mode) -> None:
        base = px4_modes.MODE_FLAG_CUSTOM_MODE_ENABLED | (
            px4_modes.MODE_FLAG_SAFETY_ARMED if self.session.armed else 0)
        self._command(now, MAV_CMD_DO_SET_MODE, [base, mode.main, mode.sub, 0, 0, 0, 0],
                      window=self.d.mode_ack_window_s)

    # ------------------------------------------------------------------ events
    def _on_event(self, ev, now: float) -> None:
        if isinstance(ev, Message):
            mid = ev.msg.get_msgId()
            if mid == MSG_LOCAL_POSITION_NED:
                self._on_position(ev.msg, now)
            elif mid == MSG_ATTITUDE_QUATERNION:
                self._on_attitude(ev.msg)
            elif mid == MSG_EXTENDED_SYS_STATE:
                self.landed_state = int(ev.msg.landed_state)
            elif mid == MSG_TIMESYNC:
                self._on_timesync(ev.msg)
            return
        if isinstance(ev, HeartbeatSeen):
            self._on_heartbeat(ev, now)
        elif isinstance(ev, CommandResult):
            self._on_command_result(ev, now)
        elif isinstance(ev, StatusText):
            self.last_statustext = ev.text
            self._emit(now, "statustext", f"[{ev.severity}] {ev.text}")
        elif isinstance(ev, ModeChanged):
            self._emit(now, "mode", f"{_mname(ev.old)} -> {_mname(ev.new)}")
        elif isinstance(ev, Armed):
            self._emit(now, "armed", "vehicle armed")
            if self.phase is Phase.ARM:
                self._start_takeoff(now)
            elif self.phase is Phase.TAKEOFF and self._deadline is not None:
                self._set_deadline(None)          # the arming is confirmed
        elif isinstance(ev, Disarmed):
            self._on_disarmed(now)
        elif isinstance(ev, LinkLost):
            self._on_link_lost(ev, now)
        elif isinstance(ev, LinkRegained):
            self._emit(now, "link", "autopilot heartbeat is back (not commanding)")
            if self.phase is Phase.FAILSAFE and self.failsafe_action == "none":
                # the vehicle's own failsafe has it; wait for its disarm, then report the loss
                self.reason_pending += "; link regained"
                if not self.session.armed:
                    self._finish(now, self.failsafe_code, self.reason_pending + ", vehicle disarmed")
                else:
                    self._set_deadline(now + self.d.land_timeout_s,
                                       self.reason_pending + f"; no disarm within {self.d.land_timeout_s:g} s",
                                       self.failsafe_code)

    def _on_heartbeat(self, ev: HeartbeatSeen, now: float) -> None:
        if ev.first:
            if ev.autopilot != px4_modes.MAV_AUTOPILOT_PX4:
                self._finish(now, ExitCode.FAILED, f"system {ev.sysid} component {ev.compid} is not "
                             f"a PX4 (HEARTBEAT.autopilot = {ev.autopilot}, expected 12)")
                return
            self._emit(now, "link", f"PX4 system {ev.sysid} in {_mname(ev.mode)}, "
                       f"{'armed' if ev.armed else 'disarmed'}, system_status {ev.system_status}")
            if self.phase is Phase.WAIT_HEARTBEAT:
                self._set_phase(Phase.WAIT_TELEMETRY, now)
                iv = round(1e6 / self.rate_hz)
                iv_att = round(1e6 / self.d.attitude_rate_hz)
                self.intervals_pending = [(MSG_LOCAL_POSITION_NED, iv), (MSG_ATTITUDE_QUATERNION, iv_att)] + [
                    (mid, -1) for mid in self.d.stop_streams
                    if mid not in (MSG_LOCAL_POSITION_NED, MSG_ATTITUDE_QUATERNION, 0, 77, 253)]
                self._next_interval(now)
                self._set_deadline(now + self.d.telemetry_timeout_s,
                                   f"no fresh, finite LOCAL_POSITION_NED and ATTITUDE_QUATERNION "
                                   f"({self.d.telemetry_ready_samples} samples) within "
                                   f"{self.d.telemetry_timeout_s:g} s", ExitCode.FAILED)
        before = self.osm.state
        state = self.osm.on_mode(ev.mode)
        if state is OffboardState.ACTIVE and before is OffboardState.REQUESTED:
            self._emit(now, "offboard", "OFFBOARD confirmed by heartbeat")
            if self.phase is Phase.REQUEST_OFFBOARD:
                self._start_arm(now)
        elif state is OffboardState.LOST and before is OffboardState.ACTIVE:
            self.streaming = False
            self._finish(now, ExitCode.MODE_TAKEN,
                         f"the vehicle left OFFBOARD for {_mname(ev.mode)} without our request: "
                         f"stopped commanding (phase {self.phase.value})")
        if self.phase is Phase.FAILSAFE and self.failsafe_action == "hold" and ev.mode == px4_modes.HOLD:
            self._finish(now, self.failsafe_code, f"{self.reason_pending}; vehicle in AUTO.LOITER")

    def _next_interval(self, now: float) -> None:
        if self.intervals_pending:
            mid, iv = self.intervals_pending[0]
            self._command(now, MAV_CMD_SET_MESSAGE_INTERVAL, [mid, iv, 0, 0, 0, 0, 0])

    def _on_command_result(self, ev: CommandResult, now: float) -> None:
        name = COMMAND_NAMES.get(ev.command, str(ev.command))
        txt = (f"{name}: {ev.result_name}" + (f" (ACKs {list(ev.acks)})" if len(ev.acks) > 1 else "")
               + (f" after {ev.attempts} attempts" if ev.attempts > 1 else ""))
        self._emit(now, "ack", txt)
        c = ev.command
        if c == MAV_CMD_SET_MESSAGE_INTERVAL:
            if self.intervals_pending:
                mid, _ = self.intervals_pending.pop(0)
                if not ev.accepted:
                    self._emit(now, "warning", f"SET_MESSAGE_INTERVAL({mid}) {ev.result_name}: "
                               f"going on with the vehicle's own rate")
            self._next_interval(now)
        elif c == MAV_CMD_DO_SET_MODE:
            if self.phase is Phase.REQUEST_OFFBOARD:
                if ev.accepted:
                    self._set_deadline(now + self.d.confirm_timeout_s,
                                       f"OFFBOARD was ACCEPTED but no heartbeat showed it within "
                                       f"{self.d.confirm_timeout_s:g} s", ExitCode.FAILED)
                else:
                    self._offboard_refused(now, ev)
            elif self.phase is Phase.FAILSAFE and not ev.accepted:
                self._emit(now, "error", f"failsafe mode change refused: {ev.result_name}")
        elif c == MAV_CMD_COMPONENT_ARM_DISARM:
            if self.phase is Phase.ARM:
                if ev.accepted:
                    # go by the ACK (the heartbeat is 1 Hz), confirm with the heartbeat
                    confirmed = bool(self.session.armed)
                    self._start_takeoff(now)
                    if not confirmed:
                        self._set_deadline(now + self.d.confirm_timeout_s,
                                           f"arming was ACCEPTED but no heartbeat showed it within "
                                           f"{self.d.confirm_timeout_s:g} s", ExitCode.FAILED)
                else:
                    self._arm_refused(now, ev)
        elif c in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH):
            if not ev.accepted and self.phase in (Phase.LAND, Phase.FAILSAFE):
                if c == MAV_CMD_NAV_LAND:
                    self._emit(now, "warning", f"NAV_LAND {ev.result_name}: trying DO_SET_MODE AUTO.LAND")
                    self._set_mode(now, px4_modes.LAND)
                else:
                    self._emit(now, "warning", f"RTL {ev.result_name}: trying NAV_LAND")
                    self._command(now, MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan])

    def _why(self, ev: CommandResult) -> str:
        s = ev.result_name
        if self.last_statustext:
            s += f"; autopilot said: {self.last_statustext!r}"
        return s

    # ------------------------------------------------------------------ OFFBOARD
    def _request_offboard(self, now: float) -> None:
        if self.done or self.phase is not Phase.REQUEST_OFFBOARD:
            return
        self.offboard_attempt += 1
        self.osm.request(now)
        self.last_statustext = None
        self._emit(now, "offboard", f"requesting OFFBOARD (attempt {self.offboard_attempt})")
        self._set_mode(now, px4_modes.OFFBOARD)
        # the ACK transaction has its own retries; this bounds the whole attempt
        total = self.d.command_timeout_s * sum(self.d.command_backoff ** i for i in range(self.d.command_retries + 1))
        self._set_deadline(now + total + self.d.mode_ack_window_s + self.d.confirm_timeout_s,
                           "OFFBOARD request got no verdict", ExitCode.FAILED)

    def _offboard_refused(self, now: float, ev: CommandResult) -> None:
        self.osm.refused()
        why = self._why(ev)
        if ev.result is None or self.offboard_attempt >= self.d.offboard_attempts:
            self._finish(now, ExitCode.REFUSED if ev.result is not None else ExitCode.FAILED,
                         f"OFFBOARD refused after {self.offboard_attempt} attempts: {why}")
            return
        wait = self.d.offboard_retry_s * 2 ** (self.offboard_attempt - 1)
        self._emit(now, "warning", f"OFFBOARD refused ({why}); retrying in {wait:g} s")
        self._set_deadline(None)
        self._schedule(now + wait, self._request_offboard)

    # ------------------------------------------------------------------ arming
    def _start_arm(self, now: float) -> None:
        self._set_phase(Phase.ARM, now)
        if self.session.armed:
            self._start_takeoff(now)
            return
        if not self.d.arm:
            self._emit(now, "arm", "waiting for an operator to arm (--no-arm)")
            self._set_deadline(now + self.d.operator_arm_timeout_s,
                               f"nobody armed the vehicle within {self.d.operator_arm_timeout_s:g} s",
                               ExitCode.FAILED)
            return
        self.arm_deadline = now + self.d.arm_timeout_s
        self._set_deadline(None)
        self._arm(now)

    def _arm(self, now: float) -> None:
        if self.done or self.phase is not Phase.ARM:
            return
        self.arm_attempts += 1
        self.last_statustext = None
        self._command(now, MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0])

    def _arm_refused(self, now: float, ev: CommandResult) -> None:
        why = self._why(ev)
        if now + self.d.arm_retry_s > self.arm_deadline:
            self._finish(now, ExitCode.REFUSED,
                         f"arming refused until the {self.d.arm_timeout_s:g} s deadline "
                         f"({self.arm_attempts} attempts): {why}")
            return
        self._emit(now, "warning", f"arming refused ({why}); retrying in {self.d.arm_retry_s:g} s")
        self._schedule(now + self.d.arm_retry_s, self._arm)

    # ------------------------------------------------------------------ flight
    def _start_takeoff(self, now: float) -> None:
        if self.phase is not Phase.ARM:
            return
        self._set_phase(Phase.TAKEOFF, now)
        self._set_deadline(None)
        self._schedule(None)
        self.takeoff_tb = None        # set by the next sample (take-off point, heading)

    def _on_disarmed(self, now: float) -> None:
        self._emit(now, "armed", "vehicle disarmed")
        if self.phase is Phase.LAND:
            self._finish(now, ExitCode.OK, "landed and disarmed")
        elif self.phase is Phase.FAILSAFE:
            self._finish(now, self.failsafe_code, f"{self.reason_pending}; landed and disarmed")
        elif self.phase in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND):
            self._finish(now, ExitCode.FAILED, f"the vehicle disarmed during {self.phase.value} "
                         f"(not requested){self._st()}")

    def _st(self) -> str:
        return f" (last STATUSTEXT: {self.last_statustext!r})" if self.last_statustext else ""

    def _on_link_lost(self, ev: LinkLost, now: float) -> None:
        self.streaming = False
        msg = (f"autopilot heartbeat lost (none for {ev.silent_s:.1f} s) in phase {self.phase.value}: "
               f"stopped streaming")
        if self.d.reconnect_timeout_s > 0 and self.phase not in (Phase.WAIT_HEARTBEAT,):
            self._emit(now, "error", msg + f"; waiting {self.d.reconnect_timeout_s:g} s for it")
            self.osm.stop()
            self.failsafe_code = ExitCode.LINK_LOST
            self.reason_pending = msg
            self.phase = Phase.FAILSAFE
            self.failsafe_action = "none"
            self._set_deadline(now + self.d.reconnect_timeout_s, msg + "; it did not come back",
                               ExitCode.LINK_LOST)
            return
        self._finish(now, ExitCode.LINK_LOST, msg)

    def _failsafe(self, now: float, action: str, code: int, why: str) -> None:
        """Leave OFFBOARD for ``action``, stop streaming, wait for the disarm (or the mode)."""
        self._emit(now, "failsafe", f"{why}: {action.upper()}, setpoint stream stopped")
        self.osm.release()
        self.streaming = False
        self.failsafe_code = int(code)
        self.failsafe_action = action
        self.reason_pending = why
        self._set_phase(Phase.FAILSAFE, now)
        self._schedule(None)
        if action == "land":
            self._command(now, MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan])
        elif action == "rtl":
            self._command(now, MAV_CMD_NAV_RETURN_TO_LAUNCH, [0] * 7)
        else:
            self._set_mode(now, px4_modes.HOLD)
        if not self.session.armed:
            self._finish(now, code, f"{why}; vehicle disarmed")
            return
        limit = self.d.land_timeout_s if action != "hold" else self.d.confirm_timeout_s
        self._set_deadline(now + limit, f"{why}; no {'disarm' if action != 'hold' else 'AUTO.LOITER'} "
                           f"within {limit:g} s", code)

    def _begin_land(self, now: float) -> None:
        self._emit(now, "land", "trajectory done: NAV_LAND")
        self.osm.release()
        self.streaming = self.d.stream_while_landing
        self._set_phase(Phase.LAND, now)
        self._command(now, MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan])
        self._set_deadline(now + self.d.land_timeout_s,
                           f"no disarm within {self.d.land_timeout_s:g} s of NAV_LAND", ExitCode.FAILED)

    # ------------------------------------------------------------------ telemetry
    def _on_attitude(self, m) -> None:
        q = (m.q1, m.q2, m.q3, m.q4)
        if not _finite(q):
            return
        n = math.sqrt(sum(c * c for c in q))
        if not 0.5 < n < 1.5:
            return
        q = tuple(c / n for c in q)
        tb = int(m.time_boot_ms)
        if self.att_tb is not None and tb < self.att_tb:
            return
        self.att_tb = tb
        self.att_euler = frames.paper_euler_from_q_ned_frd(q)

    def _on_timesync(self, m) -> None:
        """A reply to one of our TIMESYNC requests: its ts1 is the time_boot_ms (in ns) of
        the sample whose setpoint went out just before it, its tc1 the vehicle's time (ns)
        when the request arrived, so tc1 - ts1 is the loop's delay in vehicle time."""
        if m.tc1 == 0:
            return                      # the autopilot's own request: we do not sync its clock
        ts1 = m.ts1
        if ts1 not in self._ts_pending:
            self.timesync_rejected += 1     # not ours, or a duplicate
            return
        self._ts_pending.remove(ts1)
        h = (m.tc1 - ts1) / 1e6
        if not 0.0 <= h <= self.d.delay_max_s * 1000.0:
            self.timesync_rejected += 1
            return
        self.timesync_replies += 1
        self._delays_ms.append(h)
        self.delay_ms = statistics.median(self._delays_ms)

    def _on_position(self, m, now: float) -> None:
        self.samples += 1
        tb = int(m.time_boot_ms)
        last = self.last_pos_tb
        if last is not None and tb <= last:
            self.samples_stale += 1
            return
        vals = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        if not _finite(vals):
            self.samples_nonfinite += 1
            self.fresh_samples = 0
            return
        if self.att_tb is None or abs(tb - self.att_tb) > self.d.attitude_max_age_s * 1000.0:
            self.samples_no_attitude += 1
            self.fresh_samples = 0
            return
        self.last_pos_tb = tb
        self.last_fresh_at = now
        d = self.d
        gap = (tb - last) / 1000.0 if last is not None else 1.0 / self.rate_hz
        dt = min(max(gap, d.dt_min_s), d.dt_max_s)
        if dt != gap:
            self.dt_clamped += 1
        self.fresh_samples = self.fresh_samples + 1 if gap <= d.dt_max_s else 1
        pos = frames.ned_to_enu((m.x, m.y, m.z))
        vel = frames.ned_to_enu((m.vx, m.vy, m.vz))
        ph = self.phase
        if ph is Phase.WAIT_TELEMETRY:
            self.streaming = True
            if self.fresh_samples >= d.telemetry_ready_samples and not self.intervals_pending:
                self._set_phase(Phase.PRIME, now)
                self._set_deadline(now + d.telemetry_timeout_s,
                                   f"the setpoint stream could not run {d.prime_vehicle_s:g} s "
                                   f"(vehicle time) within {d.telemetry_timeout_s:g} s", ExitCode.FAILED)
        if ph in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND):
            self._fly(tb, now, pos, vel, dt)
        elif ph is Phase.LAND:
            if self.streaming:
                self._hold(tb, now, pos, vel, dt)
        elif self.streaming and ph in (Phase.WAIT_TELEMETRY, Phase.PRIME, Phase.REQUEST_OFFBOARD, Phase.ARM):
            self._idle(tb, now, pos, vel, dt)
        if self.phase is Phase.PRIME and self.osm.state is OffboardState.PRIMED:
            self._set_phase(Phase.REQUEST_OFFBOARD, now)
            self._request_offboard(now)

    def _idle(self, tb: int, now: float, pos, vel, dt: float) -> None:
        self.law_state = self.law.initial_state()
        self.airborne = False
        sp = idle_attitude_target(self.att_euler[2])
        self._send_setpoint(sp, tb, now, pos, vel, None, None, None, dt)

    def _hold(self, tb, now, pos, vel, dt) -> None:
        if self._hold_sampler is None:
            r = self.last_ref
            p = r.pos_enu_m if r is not None else pos
            self._hold_sampler = hover(p, r.yaw_rad if r is not None else self.att_euler[2])
        if self.session.armed is False:
            self._idle(tb, now, pos, vel, dt)
            return
        self._step_law(self._hold_sampler, 0, tb, now, pos, vel, dt, adapt=False)

    def _fly(self, tb: int, now: float, pos, vel, dt: float) -> None:
        d = self.d
        if self.takeoff_tb is None:
            self.takeoff_tb = tb
            self.origin_enu = pos
            start = self.traj(0.0)
            o = pos
            target = start._replace(pos_enu_m=(start.pos_enu_m[0] + o[0], start.pos_enu_m[1] + o[1],
                                               start.pos_enu_m[2] + o[2]))
            self.takeoff_ref = takeoff_reference(o, self.att_euler[2], target, d.takeoff_vehicle_s)
            self.track_t0_tb = tb + int(round(d.takeoff_vehicle_s * 1000.0))
            self.track_ref = offset(self.traj, o, 0.0)
            self._emit(now, "takeoff", f"take-off point ENU ({o[0]:.3f}, {o[1]:.3f}, {o[2]:.3f}) m, "
                       f"time_boot_ms {tb}")
        if self.phase is Phase.TAKEOFF and tb >= self.track_t0_tb:
            self._set_phase(Phase.TRACK, now)
        if self.phase is Phase.TRACK:
            t = (tb - self.track_t0_tb) / 1000.0
            if t >= d.track_vehicle_s:
                end = self.track_ref(d.track_vehicle_s)
                h_end = end.pos_enu_m[2] - self.origin_enu[2]
                if d.descend_height_m is not None and h_end > d.descend_height_m + 0.5:
                    z1 = self.origin_enu[2] + d.descend_height_m
                    target = end._replace(pos_enu_m=(end.pos_enu_m[0], end.pos_enu_m[1], z1),
                                          vel_enu_m_s=(0.0, 0.0, 0.0), acc_enu_m_s2=(0.0, 0.0, 0.0),
                                          yaw_rate_rad_s=0.0)
                    T = descent_duration_s(h_end - d.descend_height_m, d.descend_speed_m_s)
                    self.descent_ref = transition_reference(end, target, T)
                    self.descent_t0_tb = self.track_t0_tb + int(round(d.track_vehicle_s * 1000.0))
                    self.descent_end_tb = self.descent_t0_tb + int(round(T * 1000.0))
                    self._set_phase(Phase.DESCEND, now)
                    self._emit(now, "descend", f"descending {h_end - d.descend_height_m:.1f} m in "
                               f"OFFBOARD over {T:.1f} s before NAV_LAND")
                else:
                    self._begin_land(now)
                    if self.streaming:
                        self._hold(tb, now, pos, vel, dt)
                    return
        if self.phase is Phase.DESCEND:
            if tb >= self.descent_end_tb:
                self.last_ref = self.descent_ref(1e9)
                self._begin_land(now)
                if self.streaming:
                    self._hold(tb, now, pos, vel, dt)
                return
            ref_fn, t0_tb = self.descent_ref, self.descent_t0_tb
        elif self.phase is Phase.TRACK:
            ref_fn, t0_tb = self.track_ref, self.track_t0_tb
        else:
            ref_fn, t0_tb = self.takeoff_ref, self.takeoff_tb
        # safety around the take-off point
        o = self.origin_enu
        h = pos[2] - o[2]
        r = math.hypot(pos[0] - o[0], pos[1] - o[1])
        s = self.cfg.safety
        if h > s.max_altitude_m or r > s.geofence_radius_m:
            what = (f"height {h:.2f} m above take-off > max_altitude_m {s.max_altitude_m:g}"
                    if h > s.max_altitude_m else
                    f"{r:.2f} m from take-off > geofence_radius_m {s.geofence_radius_m:g}")
            self._failsafe(now, s.breach_action, ExitCode.BREACH, f"safety breach: {what}")
            return
        if not self.airborne and h > d.ground_height_m:
            self.airborne = True
            self._emit(now, "takeoff", f"airborne (height {h:.2f} m)")
        self._step_law(ref_fn, t0_tb, tb, now, pos, vel, dt, adapt=self.airborne)

    def _step_law(self, ref_fn, t0_tb, tb, now, pos, vel, dt, adapt: bool) -> None:
        """One law step on the sample at ``tb`` against the reference ``ref_fn`` (seconds
        since vehicle time ``t0_tb``), traced at ``tb``. With delay compensation (once
        TIMESYNC measured the delay H) the law sees the state predicted at tb + H, when its
        setpoint will act, never below the take-off point (the ground holds the vehicle up),
        and the reference at tb + H."""
        ref = ref_fn((tb - t0_tb) / 1000.0)
        vel_rep = vel                    # traced; the law may use the observer's
        if not self.airborne:            # on the ground: forget what was learnt
            self.law_state = self.law.initial_state()
        h = self.delay_ms + self._inner_ms
        if h > 0.0 and self.d.delay_compensation and self.origin_enu is not None:
            bias = None
            if self._kf_gains is not None or self._pobs_w > 0.0:
                vel, bias, self._kf, self._pobs = drift_kf.position_inputs(
                    self._kf, self._kf_gains, self._pobs, self._pobs_w, pos, vel,
                    active_accel(self._accels, tb, h), self._k_over_m, dt, self.airborne)
            elif self._bias_w > 0.0:
                if self._v_model is None or not self.airborne:
                    self._v_model, self._bias = vel, (0.0, 0.0, 0.0)
                else:
                    self._v_model, self._bias = observe_bias(
                        self._v_model, self._bias, vel, active_accel(self._accels, tb, h),
                        self._k_over_m, dt, self._bias_w)
                bias = self._bias
            p, v = predict(pos, vel, tb, h, self._accels, self._k_over_m, bias)
            z0 = self.origin_enu[2]
            if p[2] < z0:
                p, v = (p[0], p[1], z0), (v[0], v[1], v[2] if v[2] > 0.0 else 0.0)
            meas, law_ref = (p, v, self.att_euler[2]), ref_fn((tb + h - t0_tb) / 1000.0)
        else:
            meas, law_ref = (pos, vel, self.att_euler[2]), ref
        if not self.airborne:
            # hold the heading on the ground, as PX4 does for a landed vehicle: friction holds
            # the yaw, and a yaw demand the vehicle cannot follow winds up the attitude law
            # until the rotors saturate, which caps the thrust at lift-off
            law_ref = law_ref._replace(yaw_rad=self.att_euler[2], yaw_rate_rad_s=0.0)
        cmd, self.law_state, diag = self.law.step(self.law_state, meas, law_ref, dt, adapt=adapt)
        fhz = self.d.attitude_filter_hz
        if fhz > 0.0:                    # on the ground: the filter starts again
            self._att_f = lowpass_roll_pitch(self._att_f if self.airborne else None,
                                             cmd.roll_rad, cmd.pitch_rad, dt, fhz)
            cmd = cmd._replace(roll_rad=self._att_f[0], pitch_rad=self._att_f[1])
        self.last_ref = ref
        if self.d.delay_compensation:
            self._accels.append((tb,) + thrust_accel(cmd[0], cmd[1], cmd[2], cmd[3], *self._mass_g))
        try:
            sp = encode_attitude_target(cmd, self.cfg.vehicle, yaw_rate_feedforward=self.d.yaw_rate_feedforward)
        except SetpointError as exc:
            self.setpoints_refused += 1
            if self.setpoints_refused <= 10:
                self._emit(now, "error", f"setpoint refused (not sent): {exc}")
            return
        self._send_setpoint(sp, tb, now, pos, vel_rep, ref, cmd, diag, dt, adapt)

    def _send_setpoint(self, sp, tb, now, pos, vel, ref, cmd, diag, dt, adapt=False) -> None:
        if not self.streaming:
            return
        self.session.send_frame(attitude_target_frame(self._sp_encoder, sp, tb,
                                                      self.session.target_system, 1))
        self.setpoints_sent += 1
        if self.osm.state in (OffboardState.IDLE, OffboardState.PRIMED, OffboardState.REQUESTED,
                              OffboardState.ACTIVE):
            self.osm.setpoint_sent(tb / 1000.0)
        if self.d.delay_compensation and (self._next_timesync_tb is None or tb >= self._next_timesync_tb):
            # right behind the setpoint, stamped with its sample's time (ns): the reply's tc1
            # is the vehicle time when both arrived (PX4 answers any tc1 = 0 request)
            self._next_timesync_tb = tb + 1000.0 / self.d.timesync_rate_hz
            ts1 = tb * 1_000_000
            self._ts_pending.append(ts1)
            self.session.send(self.mav.timesync_encode(0, ts1))
            self.timesync_sent += 1
        # the weight norm, not the weights: the trace must not keep every step's weights alive
        w = self.law_state[0]
        if w is not self._norm_of:
            self._norm_of, self._w_norm = w, RbfNetwork.norm(w)
        # the raw (immutable) pieces; trace_row() flattens them (after the flight, or in the
        # trace writer's chunks)
        ph = PHASE_CODES[self.phase]
        if ph == _TRACK_CODE:
            self.track_last_tb = tb
        entry = (now, tb, ph, dt, pos, vel, self.att_euler, ref, cmd, sp, diag, self._w_norm, adapt)
        self.trace_phase = ph
        self.trace_len += 1
        if self.trace_writer is not None:
            self.trace_writer.add(entry)
        else:
            self.trace.append(entry)

    def trace_rows(self) -> list[tuple]:
        """The in-memory trace as flat rows of TRACE_FIELDS."""
        return [trace_row(e) for e in self.trace]

    # ------------------------------------------------------------------ summary
    def stats(self) -> dict:
        c = self.codec.counters
        return {"samples": self.samples, "samples_stale": self.samples_stale,
                "samples_nonfinite": self.samples_nonfinite,
                "samples_without_attitude": self.samples_no_attitude,
                "dt_clamped": self.dt_clamped, "setpoints_sent": self.setpoints_sent,
                "setpoints_refused": self.setpoints_refused,
                "duplicate_acks": self.session.duplicate_acks, "stray_acks": self.session.stray_acks,
                "offboard_attempts": self.offboard_attempt, "arm_attempts": self.arm_attempts,
                "loop_delay_ms": self.delay_ms, "timesync": {
                    "sent": self.timesync_sent, "replies": self.timesync_replies,
                    "rejected": self.timesync_rejected},
                "link": c.as_dict(),
                "unsigned_heartbeats_by_system": {str(k): v for k, v in
                                                  sorted(c.unsigned_heartbeats.items())}}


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


def _mname(mode) -> str:
    return "UNKNOWN" if mode is None else mode.name
