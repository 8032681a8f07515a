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

DaemonCore is the phase machine; its parts: the exchange with the autopilot (link
supervision, commands and their verdicts: ``daemon_autopilot.py``), the position samples and
the flight on them (``daemon_flight.py``) and the control step (``daemon_control.py``).
"""

from __future__ import annotations

import math
from typing import Callable, Optional

from . import daemon_autopilot, daemon_flight, px4_modes
from .daemon_autopilot import (MAV_CMD_DO_SET_MODE, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH,
                               MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED, mode_name)
from .daemon_control import ControlStep
from .daemon_flight import TRACE_FIELDS, trace_row  # noqa: F401  (re-exported)
from .exit_codes import ExitCode  # noqa: F401  (re-exported: the flight's exit codes)
from .phases import PHASE_CODES, Phase  # noqa: F401  (re-exported)
from .link import (Armed, CommandResult, Disarmed, HeartbeatSeen, LinkLost, LinkRegained,
                   MavlinkSession, Message, ModeChanged, OffboardStateMachine, SessionConfig,
                   StatusText)
from .link.session import SESSION_MESSAGE_IDS
from .trajectory import make_trajectory
from .transport.codec import MavCodec
from .transport.fastframe import AttitudeTargetEncoder

MSG_TIMESYNC = 111
# the messages the daemon reads; the codec checks and counts every other frame without
# building a pymavlink object for it (a message read in _on_event must be listed here)
DAEMON_MESSAGE_IDS = SESSION_MESSAGE_IDS | {MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED,
                                            MSG_TIMESYNC}
TELEMETRY_LOST_S = 1.0          # in flight, no fresh sample this long (daemon clock) -> failsafe

_TELEMETRY_WATCHED = (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND)   # TELEMETRY_LOST_S applies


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
        self.osm = OffboardStateMachine(d.prime_vehicle_s)
        self.control = ControlStep(cfg)    # the law, the predictor and observers, the delay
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
        # telemetry
        self.last_pos_tb: Optional[int] = None
        self.att_tb: Optional[int] = None
        self.att_euler: Optional[tuple] = None
        self.fresh_samples = 0
        self.last_fresh_at: Optional[float] = None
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
        self.arm_retry_tb: Optional[int] = None    # vehicle time of the next arming attempt
        self.failsafe_code: Optional[int] = None
        self.failsafe_action: Optional[str] = None
        self.intervals_pending: list[int] = []
        self.reason_pending = ""
        self.stop_requests: list[tuple[float, str]] = []   # (now, why) of request_stop (replay)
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
        self._set_phase(Phase.WAIT_HEARTBEAT, now)
        self._set_deadline(now + self.d.heartbeat_timeout_s,
                           f"no heartbeat from an autopilot (component 1) within "
                           f"{self.d.heartbeat_timeout_s:g} s", ExitCode.FAILED)
        return self.session.datagrams_to_send(now)

    def on_datagram(self, data: bytes, now: float) -> list[bytes]:
        if not self.done:
            for ev in self.session.receive_datagram(data, now):
                self._on_event(ev, now)
                if self.done:
                    break
        dl = self.next_deadline()
        if dl is not None and dl <= now:
            return self.on_timer(now)
        return self.session.datagrams_to_send(now)

    def on_timer(self, now: float) -> list[bytes]:
        if not self.done:
            for ev in self.session.handle_timer(now):
                self._on_event(ev, now)
                if self.done:
                    break
        if not self.done:
            self._check_timers(now)
        return self.session.datagrams_to_send(now)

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
        return self.session.datagrams_to_send(now)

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
            if code in (ExitCode.REFUSED, ExitCode.FAILED):
                msg += self._st()
            if self.phase is Phase.WAIT_HEARTBEAT:
                msg += daemon_autopilot.unsigned_heartbeats_note(self)
            if self.phase in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND):
                self._failsafe(now, "land", code, msg)
            else:
                self._finish(now, code, msg)
            return
        if (self.phase in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND) and self.last_fresh_at is not None
                and now >= self.last_fresh_at + TELEMETRY_LOST_S):   # as next_deadline (no rounding gap)
            self._failsafe(now, "land", ExitCode.FAILED,
                           f"no fresh position sample for {TELEMETRY_LOST_S:g} s in flight")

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
                daemon_flight.on_position(self, ev.msg, now)
            elif mid == MSG_ATTITUDE_QUATERNION:
                daemon_flight.on_attitude(self, ev.msg)
            elif mid == MSG_TIMESYNC:
                self.control.on_timesync(ev.msg)
            return
        if isinstance(ev, HeartbeatSeen):
            daemon_autopilot.on_heartbeat(self, ev, now)
        elif isinstance(ev, CommandResult):
            daemon_autopilot.on_command_result(self, ev, now)
        elif isinstance(ev, StatusText):
            self.last_statustext = ev.text
            self._emit(now, "statustext", f"[{ev.severity}] {ev.text}")
        elif isinstance(ev, ModeChanged):
            self._emit(now, "mode", f"{mode_name(ev.old)} -> {mode_name(ev.new)}")
        elif isinstance(ev, Armed):
            self._emit(now, "armed", "vehicle armed")
            if self.phase is Phase.ARM:
                self._start_takeoff(now)
            elif self.phase is Phase.TAKEOFF and self._deadline is not None:
                self._set_deadline(None)          # the arming is confirmed
        elif isinstance(ev, Disarmed):
            self._on_disarmed(now)
        elif isinstance(ev, LinkLost):
            daemon_autopilot.on_link_lost(self, ev, now)
        elif isinstance(ev, LinkRegained):
            daemon_autopilot.on_link_regained(self, now)

    # ------------------------------------------------------------------ flight phases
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

    # ------------------------------------------------------------------ summary
    def trace_rows(self) -> list[tuple]:
        """The in-memory trace as flat rows of TRACE_FIELDS."""
        return [trace_row(e) for e in self.trace]

    def stats(self) -> dict:
        c = self.codec.counters
        return {"samples": self.samples, "samples_stale": self.samples_stale,
                "samples_nonfinite": self.samples_nonfinite,
                "samples_without_attitude": self.samples_no_attitude,
                "dt_clamped": self.dt_clamped, "setpoints_sent": self.setpoints_sent,
                "setpoints_refused": self.setpoints_refused,
                "duplicate_acks": self.session.duplicate_acks, "stray_acks": self.session.stray_acks,
                "offboard_attempts": self.offboard_attempt, "arm_attempts": self.arm_attempts,
                "loop_delay_ms": self.control.delay_ms, "timesync": {
                    "sent": self.control.timesync_sent, "replies": self.control.timesync_replies,
                    "rejected": self.control.timesync_rejected},
                "link": c.as_dict(),
                "unsigned_heartbeats_by_system": {str(k): v for k, v in
                                                  sorted(c.unsigned_heartbeats.items())}}
