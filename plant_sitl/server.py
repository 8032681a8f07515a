"""The SITL's MAVLink side, sans-I/O: datagrams and simulation time in, datagrams out.

:class:`SitlServer` owns the simulated vehicle, the autopilot shell and one MAVLink endpoint
(:class:`offboard.transport.codec.MavCodec`, so one sequence counter) per link:

* ``offboard`` - PX4's onboard/API link (14580 -> 14540), MAVLINK_MODE_ONBOARD stream rates;
* ``gcs``      - PX4's GCS link (18570 -> 14550), normal-mode rates as raised by PX4's SITL
  startup script.

``receive(link, datagram)`` handles one datagram at the current simulation time (each
datagram is parsed on its own; every byte lands in the link's counters). ``step()`` advances
one plant step and queues what falls due (streams, ACKs, STATUSTEXT); ``advance(n)`` does n
steps exactly as n ``step()`` calls, in segments between autopilot ticks and stream emissions
(the vehicle, compiled or not, steps a segment in one call); ``pop_out()`` hands the
queued ``(link, datagram)`` pairs to whoever owns the sockets. Nothing here reads a clock or
touches a socket: the runner (``runner.py``) and the tests drive it.

Timestamps on the wire (time_boot_ms, time_usec, TIMESYNC ns) are the simulation's clock;
SYSTEM_TIME.time_unix_usec is ``unix_epoch_us`` (the wall clock at boot) plus simulation time.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink2

from offboard.control import AttitudeThrustCmd
from offboard.transport.codec import SIGNING_EPOCH_US, MavCodec

from . import mission as mission_proto
from . import navigator as nv
from . import streams, wire
from .autopilot import (ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED, UNSUPPORTED, Autopilot,
                        Setpoint, SetpointKind)
from .clock import SimClock
from .framing import FastEncoder
from .identity import CAPABILITIES, FLIGHT_SW_VERSION
# message ids, and the stream tables of each link
from .streams import (ALTITUDE, ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET, AUTOPILOT_VERSION,
                      BATTERY_STATUS, EXTENDED_SYS_STATE, GCS_RATES_HZ, GLOBAL_POSITION_INT,
                      HEARTBEAT, HIGHRES_IMU, HOME_POSITION, LOCAL_POSITION_NED, MISSION_CURRENT,
                      ODOMETRY, ONBOARD_RATES_HZ, PING, POSITION_TARGET_LOCAL_NED, SYS_STATUS, SYSTEM_TIME,
                      TIMESYNC, VFR_HUD)
from .lockstep import StampCheck
from .noise import TelemetryModel
from .params import HASH_NAME, PARAM_LIST, UINT32, BURST_PERIOD_US, ListSender, ParamTable
from .truth import TruthRecorder
from .vehicle_jit import make_vehicle

M = mavlink2
NAN = float("nan")

STREAMABLE = frozenset(ONBOARD_RATES_HZ) | {HIGHRES_IMU, TIMESYNC, ODOMETRY}
REQUESTABLE = STREAMABLE | {AUTOPILOT_VERSION}

# AUTOPILOT_VERSION: the capability table and PX4's version encoding live in identity.py

# SYS_STATUS sensor bits: gyro, accel, mag, baro, GPS, rate control, attitude stab., yaw,
# altitude control, xy control, motor outputs, AHRS, pre-arm check
_SENSORS = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 0x200000
_PREARM = 0x10000000

# MAV_CMD
CMD_NAV_RTL, CMD_NAV_LAND, CMD_NAV_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE, CMD_DO_FLIGHTTERMINATION, CMD_DO_REPOSITION = 176, 185, 192
CMD_NAV_LOITER_UNLIM, CMD_DO_ORBIT, CMD_DO_CHANGE_SPEED, CMD_DO_SET_HOME = 17, 34, 178, 179
CMD_DO_PAUSE_CONTINUE, CMD_PREFLIGHT_REBOOT_SHUTDOWN, CMD_MISSION_START = 193, 246, 300
UNSUPPORTED_MAV_FRAME = 19                     # MAV_RESULT
_INT32_MAX = 2147483647
CMD_ARM_DISARM, CMD_GET_HOME_POSITION = 400, 410
CMD_GET_MESSAGE_INTERVAL, CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE = 510, 511, 512
CMD_REQUEST_PROTOCOL_VERSION, CMD_REQUEST_AUTOPILOT_CAPABILITIES = 519, 520
FORCE_MAGIC = 21196
_BROADCAST_OK = {CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_REQUEST_PROTOCOL_VERSION}

# PX4 accepts these unsigned even when signing is required
_EARTH_FIELD_NED_GAUSS = (0.21, 0.015, 0.43)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
STATUSTEXT_MAX_CHARS = 126      # PX4's mavlink_log.text is char[127], NUL-terminated
_NAN21 = (float("nan"),) * 21


def _f(x) -> bool:
    return isinstance(x, float) and math.isfinite(x) or isinstance(x, int)


class Link:
    """One MAVLink link: its codec (sequence, signing, counters), its stream table and output.

    ``quiet_until_heard``: only HEARTBEAT is sent until something arrives on the link (used for
    the GCS link, so that nobody listening costs no CPU; a ground station that listens first
    hears the heartbeat, answers with its own, and then gets every stream)."""

    def __init__(self, name: str, codec: MavCodec, default_rates_hz: dict[int, float],
                 quiet_until_heard: bool = False):
        self.name = name
        self.codec = codec
        self.quiet = quiet_until_heard
        self.default_interval_us = {mid: int(round(1e6 / hz)) for mid, hz in default_rates_hz.items()}
        self.interval_us: dict[int, int] = dict(self.default_interval_us)
        self.next_us: dict[int, int] = {mid: 0 for mid in self.interval_us}
        self.next_min = 0                       # <= min(next_us.values()): nothing due before
        self.out: list[bytes] = []
        self.peer_ids: tuple[int, int] | None = None
        self.fast = FastEncoder(codec)
        self.statustext_id = 0                  # PX4's per-link STATUSTEXT id counter
        self.sent_once: set[int] = set()        # streams sent on change only, already sent
        self.param_list = ListSender()          # PARAM_REQUEST_LIST, paced (params.py)
        self.param_done = False                 # the list is out: its schedule ends

    def set_interval(self, mid: int, interval_us: int | None, now_us: int) -> None:
        if interval_us is None:
            self.interval_us.pop(mid, None)
            self.next_us.pop(mid, None)
        else:
            self.interval_us[mid] = interval_us
            self.next_us[mid] = now_us + interval_us if mid in self.next_us else now_us
        self.next_min = min(self.next_us.values(), default=math.inf)


class SitlServer:
    LINKS = ("offboard", "gcs")

    def __init__(self, cfg, *, unix_epoch_us: int = 1_700_000_000_000_000,
                 packet_log: Callable[[str, str, bytes], None] | None = None,
                 log_outgoing: bool = True):
        self.cfg = cfg
        sc = cfg.sitl
        self.sysid = sc.sysid
        self.compid = sc.compid
        self.unix_epoch_us = int(unix_epoch_us)
        self.packet_log = packet_log            # (direction 'in'/'out', link, frame bytes)
        # log_outgoing=False: the owner of the sockets logs what it takes from ``link.out``
        self._log_out = packet_log if log_outgoing else None
        self.clock = SimClock(cfg.sim.plant_rate_hz)
        self.params = ParamTable(self)
        self._power_on()
        self.physics_backend = getattr(self.vehicle, "backend", "python")
        self.stamps = StampCheck()          # does each client stamp vehicle time (lockstep)
        self.links = {
            "offboard": Link("offboard", MavCodec(self.sysid, self.compid), ONBOARD_RATES_HZ),
            "gcs": Link("gcs", MavCodec(self.sysid, self.compid), GCS_RATES_HZ, quiet_until_heard=True),
        }
        self.ap_every = max(1, int(round(cfg.sim.plant_rate_hz / 100.0)))
        self.counters = {"handled": 0, "refused_setpoints": 0, "foreign_target": 0, "ignored_messages": 0,
                         "commands": 0, "unsupported_commands": 0, "param_sets": 0, "param_unknown": 0,
                         "statustexts": 0, "pings_answered": 0, "timesync_answered": 0, "ftp_nak": 0,
                         "signing_installed": 0, "signing_refused_armed": 0}
        self.refused_reasons: dict[str, int] = {}
        self.ignored_by_id: dict[int, int] = {}
        self.pos_sample_ms: int | None = None     # set when the offboard link published a position
        self.truth = TruthRecorder()        # in memory; the runner streams it to truth.npz
        self._ping_seq = 0
        self._snap_k = -1
        self._snap = None
        self._next_due = 0
        self._due_k = 0                      # the step count at which _next_due is reached
        self._ap_dt = self.ap_every * self.clock.dt_s
        self._ev_sent = 0
        self._att_target_mask = 0b111
        self._mission_next_us = 0            # MISSION_ITEM_REACHED repeats at 1 Hz
        self.reboots = 0
        self._mission_link = "gcs"           # the link of the last mission transfer
        self._mission_seq_sent = -1
        self._reached_repeats = 0

    def _setup_signing(self, m) -> None:
        """PX4: SETUP_SIGNING addressed to us installs the key for every link (PX4 keeps one
        key for all its MAVLink instances, persisted; here for the process's life), with the
        message's initial_timestamp; refused, silently, while armed. An all-zero key turns
        signing off. Whether unsigned frames are then refused stays as started
        (--require-signing, PX4's MAV_SIGN_CFG)."""
        if not self._for_me(m.target_system, m.target_component):
            self.counters["foreign_target"] += 1
            return
        if self.ap.armed:
            self.counters["signing_refused_armed"] += 1
            return
        key = bytes(m.secret_key)
        for link in self.links.values():
            codec = link.codec
            if not any(key):
                codec.clear_signing()
                continue
            codec.setup_signing(key, now_us=SIGNING_EPOCH_US + 10 * int(m.initial_timestamp),
                                require_signing=codec.require_signing)
        self.counters["signing_installed"] += 1

    # ------------------------------------------------------------------ time
    @property
    def t_s(self) -> float:
        return self.clock.t_s

    @property
    def time_boot_ms(self) -> int:
        return self.clock.time_boot_ms

    # ------------------------------------------------------------------ output
    @property
    def geo(self):
        """The one local <-> global conversion (plant_sitl/geo.py), the autopilot's."""
        return self.ap.proj

    def _send(self, link: Link, msg) -> None:
        if msg.__class__ is tuple:          # (message class, field values) from _build
            buf = link.fast.encode_values(msg[0], msg[1])
        else:
            buf = link.fast.encode(msg)
        link.out.append(buf)
        if self._log_out is not None:
            self._log_out("out", link.name, buf)

    def pop_out(self) -> list[tuple[str, bytes]]:
        out = []
        for link in self.links.values():
            if link.out:
                out.extend((link.name, b) for b in link.out)
                link.out.clear()
        return out

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        """One plant step; then whatever falls due at the new simulation time."""
        self._segment(1)

    def advance(self, max_steps: int, stop_at_sample: bool = True) -> int:
        """Up to ``max_steps`` plant steps, exactly as as many ``step()`` calls, in segments
        (see ``_segment``); with ``stop_at_sample`` it returns after the step that published
        the offboard link's position sample (``pos_sample_ms`` set, as after that ``step()``).
        Returns the steps done."""
        done = self._segment(max_steps)
        while done < max_steps and not (stop_at_sample and self.pos_sample_ms is not None):
            done += self._segment(max_steps - done)
        return done

    def _segment(self, max_steps: int) -> int:
        """Up to ``max_steps`` plant steps in one segment, exactly as as many ``step()`` calls:
        the segment ends at the next autopilot tick or at the step after which streams fall
        due, whichever comes first; returns the steps done. With a telemetry reporting delay
        (a sample recorded after every step) it is one step."""
        clock = self.clock
        k = clock.k
        ae = self.ap_every
        if k % ae == 0:
            self.ap.tick(k * clock.dt_s, self._ap_dt)        # k * dt_s is clock.t_s
            if k * clock.dt_us >= self._mission_next_us or self.ap.nav.reached_events \
                    or self.ap.mp.state != mission_proto.IDLE:
                self._mission_io(k * clock.dt_us)
        end = k + 1
        if max_steps > 1 and self._record is None:
            end = k - k % ae + ae
            if self._due_k < end:
                end = self._due_k
            if k + max_steps < end:
                end = k + max_steps
            if end <= k:
                end = k + 1
        n = end - k
        if n == 1:
            self.vehicle.step()
        elif self._vadvance is not None:
            self._vadvance(n)
        else:
            vstep = self.vehicle.step
            for _ in range(n):
                vstep()
        clock.k = end                                         # clock.advance(n)
        if self._record is not None:
            self._record(end, self.vehicle)
        self.pos_sample_ms = None
        if len(self.ap.events) > self._ev_sent:
            self._flush_events()
        if end >= self._due_k:                                # clock.t_us >= self._next_due
            self._emit_streams()
        return n

    def steps_until(self, t_s: float) -> int:
        """Steps from now to the first step count whose time (k dt, as ``t_s``) is >= t_s."""
        clock = self.clock
        j = clock.first_step_where(t_s, lambda k, dt=clock.dt_s: k * dt >= t_s)
        return (1 << 62) if j == math.inf else j - clock.k

    def lockstep_steps_left(self) -> int:
        """Steps from now until ``lockstep_engaged()`` turns false (at least 1 while it is
        true): the first k with k dt - last_sp_t > COM_OF_LOSS_T."""
        last = self.ap.last_sp_t
        loss = self.ap.p["COM_OF_LOSS_T"]
        clock = self.clock
        return clock.first_step_where(last + loss,
                                      lambda k, dt=clock.dt_s: k * dt - last > loss) - clock.k

    def run_steps(self, n: int) -> None:
        self.advance(n, stop_at_sample=False)

    def run_until(self, t_s: float) -> None:
        while self.clock.t_s < t_s - 1e-12:
            self.step()

    def _flush_events(self) -> None:
        # as PX4 (v1.13+, mavlink/streams/STATUSTEXT.hpp): the log text (char[127] in
        # PX4's mavlink_log, so at most 126 characters) goes out in 50-character chunks with
        # the same ``id`` and chunk_seq 0, 1, ...; the id counts every message sent on the link,
        # from 0; a text that is not a multiple of 50 long ends with its NUL padding
        for ev in self.ap.events[self._ev_sent:]:
            text = ev.text.encode()[:STATUSTEXT_MAX_CHARS]
            self.counters["statustexts"] += 1
            for link in self.links.values():
                sid = link.statustext_id
                link.statustext_id = (sid + 1) & 0xFFFF
                for seq, i in enumerate(range(0, len(text), 50)):
                    self._send(link, (M.MAVLink_statustext_message,
                                      (ev.severity, text[i:i + 50], sid, seq)))
        self._ev_sent = len(self.ap.events)

    def _emit_streams(self) -> None:
        now = self.clock.t_us
        nxt = math.inf
        for link in self.links.values():
            lmin = link.next_min
            if lmin > now:                   # nothing due on this link
                if lmin < nxt:
                    nxt = lmin
                continue
            lmin = math.inf
            due = link.next_us
            for mid, t_next in due.items():
                if t_next <= now:
                    iv = link.interval_us[mid]
                    # drift-free schedule; skip missed periods instead of bursting
                    t_next += iv
                    if t_next <= now:
                        t_next = now + iv
                    due[mid] = t_next
                    if link.quiet and mid != HEARTBEAT:
                        continue
                    if mid == PARAM_LIST:
                        self._param_burst(link)
                    else:
                        msg = self._build(mid, link)
                        if msg is not None:              # None: nothing to say (streams.py)
                            self._send(link, msg)
                        if mid == LOCAL_POSITION_NED and link.name == "offboard":
                            self.pos_sample_ms = self.clock.time_boot_ms
                            self._record_truth()
                if t_next < lmin:
                    lmin = t_next
            if link.param_done:
                link.param_done = False
                link.set_interval(PARAM_LIST, None, now)
                lmin = link.next_min
            link.next_min = lmin
            if lmin < nxt:
                nxt = lmin
        self._next_due = nxt
        self._due_k = self.clock.first_step_at_or_after_us(nxt)

    def _reschedule(self) -> None:
        self._next_due = min((t for link in self.links.values() for t in link.next_us.values()),
                             default=math.inf)
        self._due_k = self.clock.first_step_at_or_after_us(self._next_due)

    # ------------------------------------------------------------------ telemetry
    def snapshot(self):
        k = self.clock.k
        if self._snap_k != k:
            self._snap = self.telemetry.sample(k)
            self._snap_k = k
        return self._snap

    def _record_truth(self) -> None:
        v = self.vehicle
        x = v.x
        self.truth.append(self.clock.t_s, self.clock.time_boot_ms, (x[1], x[0], -x[2]),
                          (x[4], x[3], -x[5]), wire.q_ned_frd_from_euler_enu(x[6], x[7], x[8]),
                          self.ap.armed, wire.custom_mode_of(self.ap.nav_state))

    def _build(self, mid: int, link: Link):
        mav = link.codec.mav
        ms = self.clock.time_boot_ms
        us = self.clock.t_us
        ap = self.ap
        if mid == HEARTBEAT:
            mode = ap.nav_state
            return (M.MAVLink_heartbeat_message,
                    (2, 12, wire.base_mode_of(mode, ap.armed, ap.sp is not None),
                     wire.custom_mode_of(mode), ap.system_status(self.t_s), 3))
        if mid == SYS_STATUS:
            health = _SENSORS | (_PREARM if ap.arming_check(self.t_s) is None else 0)
            return (M.MAVLink_sys_status_message, (_SENSORS | _PREARM, _SENSORS | _PREARM, health,
                                                   150, 16200, -1, 100, 0, 0, 0, 0, 0, 0))
        if mid == SYSTEM_TIME:
            return (M.MAVLink_system_time_message, (self.unix_epoch_us + us, ms))
        if mid == PING:
            self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
            return (M.MAVLink_ping_message, (us, self._ping_seq, 0, 0))
        if mid == TIMESYNC:
            return (M.MAVLink_timesync_message, (0, us * 1000))
        if mid == BATTERY_STATUS:
            return mav.battery_status_encode(0, 1, 3, 2500, [4050, 4050, 4050, 4050] + [65535] * 6,
                                             -1, -1, -1, 100)
        if mid == HOME_POSITION:
            lat, lon, alt = self.ap.home_global()
            he = self.ap.home_enu
            return mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                            int(round(alt * 1000)), he[1], he[0], -he[2],
                                            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
        if mid == EXTENDED_SYS_STATE:
            return (M.MAVLink_extended_sys_state_message, (0, ap.landed_state()))
        if mid == ATTITUDE_TARGET:
            c = self.vehicle.att_cmd
            q = wire.q_ned_frd_from_euler_enu(c.roll_rad, c.pitch_rad, c.yaw_rad)
            thr = wire.norm_from_thrust_n(c.thrust_n, self.cfg.plant)
            return (M.MAVLink_attitude_target_message,
                    (ms, 0b111, q, 0.0, 0.0, -c.yaw_rate_rad_s, thr))
        if mid == POSITION_TARGET_LOCAL_NED:
            r = self.vehicle.pos_ref
            if self.vehicle.source == "position" and r is not None:
                p = wire.ned_from_enu(r.pos_enu_m)
                vv = wire.ned_from_enu(r.vel_enu_m_s)
                return (M.MAVLink_position_target_local_ned_message,
                        (ms, 1, 0b0000_1001_1100_0000, p[0], p[1], p[2], vv[0], vv[1], vv[2],
                         NAN, NAN, NAN, wire.yaw_ned_from_yaw_enu(r.yaw_rad), NAN))
            return (M.MAVLink_position_target_local_ned_message,
                    (ms, 1, 0x0DFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN))
        s = self.snapshot()
        if mid == ATTITUDE:
            r, p, y = s.euler_ned
            w = s.rates_frd
            return (M.MAVLink_attitude_message, (ms, r, p, y, w[0], w[1], w[2]))
        if mid == ATTITUDE_QUATERNION:
            w = s.rates_frd
            q = s.q_ned_frd
            return (M.MAVLink_attitude_quaternion_message,
                    (ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], _ZERO4))
        if mid == LOCAL_POSITION_NED:
            p, v = s.pos_ned, s.vel_ned
            return (M.MAVLink_local_position_ned_message, (ms, p[0], p[1], p[2], v[0], v[1], v[2]))
        if mid == GLOBAL_POSITION_INT:
            lat, lon, alt = self.geo.global_int_from_ned(s.pos_ned)
            v = s.vel_ned
            hdg = int(round(math.degrees(s.euler_ned[2]) * 100.0)) % 36000
            return (M.MAVLink_global_position_int_message,
                    (ms, lat, lon, int(round(alt * 1000)), int(round(-s.pos_ned[2] * 1000)),
                     int(round(v[0] * 100)), int(round(v[1] * 100)), int(round(v[2] * 100)), hdg))
        if mid == VFR_HUD:
            v = s.vel_ned
            hdg = int(round(math.degrees(s.euler_ned[2]))) % 360
            thr = wire.norm_from_thrust_n(self.vehicle.u[0], self.cfg.plant)
            return (M.MAVLink_vfr_hud_message,
                    (math.hypot(v[0], v[1]), math.hypot(v[0], v[1]), hdg,
                     int(round(100 * max(0.0, min(1.0, thr)))),
                     self.geo.origin.alt_m - s.pos_ned[2], -v[2]))
        if mid == HIGHRES_IMU:
            a, w = s.acc_frd, s.rates_frd
            mag = wire.qrot(wire.qconj(s.q_ned_frd), _EARTH_FIELD_NED_GAUSS)
            alt = self.geo.origin.alt_m - s.pos_ned[2]
            press = streams.pressure_hpa(alt)
            return (M.MAVLink_highres_imu_message,
                    (us, a[0], a[1], a[2], w[0], w[1], w[2], mag[0], mag[1], mag[2], press, 0.0,
                     alt, 25.0, 0x1FFF, 0))
        if mid == ALTITUDE:
            up = -s.pos_ned[2]
            amsl = self.geo.origin.alt_m + up
            return (M.MAVLink_altitude_message, (us, amsl, amsl, up, up, NAN, up))
        if mid == ODOMETRY:
            q = s.q_ned_frd
            vb = wire.qrot(wire.qconj(q), s.vel_ned)
            w = s.rates_frd
            p = s.pos_ned
            return (M.MAVLink_odometry_message,
                    (us, 1, 12, p[0], p[1], p[2], q, vb[0], vb[1], vb[2], w[0], w[1], w[2],
                     _NAN21, _NAN21, 0, 0, 100))
        if mid == AUTOPILOT_VERSION:
            return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0,
                                                [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                0x5349544C00000000 + self.sysid - 1)
        return streams.build(self, mid, link)

    # ------------------------------------------------------------------ receive
    def receive(self, link_name: str, datagram: bytes) -> None:
        """Handle one datagram heard on ``link_name`` at the current simulation time."""
        link = self.links[link_name]
        msgs = link.codec.decode(datagram)
        if msgs and link.quiet:
            link.quiet = False
        for m in msgs:
            if self.packet_log is not None:
                self.packet_log("in", link_name, bytes(m.get_msgbuf()))
            try:
                self._handle(link, m)
            except (ValueError, TypeError, OverflowError, struct.error) as exc:
                # never crash on input: count it (a value pymavlink decoded but we cannot use)
                self._refuse(f"unusable:{m.get_type()}:{type(exc).__name__}")
        if len(self.ap.events) > self._ev_sent:
            self._flush_events()

    def _refuse(self, reason: str) -> None:
        self.counters["refused_setpoints"] += 1
        self.refused_reasons[reason] = self.refused_reasons.get(reason, 0) + 1
        self.ap.counters["refused_setpoints"] += 1

    def _ignore(self, mid: int) -> None:
        self.counters["ignored_messages"] += 1
        self.ignored_by_id[mid] = self.ignored_by_id.get(mid, 0) + 1

    def _for_me(self, ts: int, tc: int) -> bool:
        return ts in (self.sysid, 0) and tc in (self.compid, 0)

    def _handle(self, link: Link, m) -> None:
        mid = m.get_msgId()
        if mid in _HANDLED:
            self.counters["handled"] += 1
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            link.peer_ids = (m.get_srcSystem(), m.get_srcComponent())
        elif mid == M.MAVLINK_MSG_ID_COMMAND_LONG:
            self._command(link, m, m.command, (m.param1, m.param2, m.param3, m.param4, m.param5,
                                               m.param6, m.param7), m.target_system, m.target_component)
        elif mid == M.MAVLINK_MSG_ID_COMMAND_INT:
            z = float(m.z)
            if m.frame in (3, 6):           # GLOBAL_RELATIVE_ALT(_INT): z above home -> AMSL
                z += self.ap.home_global()[2]
            self._command(link, m, m.command, (m.param1, m.param2, m.param3, m.param4,
                                               m.x * 1e-7 if m.x != _INT32_MAX else NAN,
                                               m.y * 1e-7 if m.y != _INT32_MAX else NAN, z),
                          m.target_system, m.target_component, frame=m.frame)
        elif mid == M.MAVLINK_MSG_ID_SET_MODE:
            if m.target_system != self.sysid:
                self.counters["foreign_target"] += 1
                return
            main, sub = wire.mode_of_custom(m.custom_mode)
            if not m.base_mode & wire.FLAG_CUSTOM:
                result = TEMPORARILY_REJECTED
            else:
                result = self.ap.set_mode(self.t_s, wire.mode_from_set_mode(main, sub))
            self._ack(link, m, CMD_DO_SET_MODE, result)
        elif mid == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            self._set_attitude_target(m)
        elif mid == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            self._set_position_target(m)
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if m.target_system == self.sysid and m.target_component in (self.compid, 0):
                if link.param_list.request():
                    link.set_interval(PARAM_LIST, BURST_PERIOD_US, self.clock.t_us)
                    self._reschedule()
            else:
                self.counters["foreign_target"] += 1
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if not self._for_me(m.target_system, m.target_component):
                self.counters["foreign_target"] += 1
                return
            names = self.params.names
            if m.param_index >= 0:
                if m.param_index < len(names):
                    self._param_value(link, names[m.param_index], m.param_index)
            else:
                name = _pid(m.param_id)
                if name == HASH_NAME:
                    self._param_value(link, HASH_NAME, -1)
                elif name in self.params.values:
                    self._param_value(link, name, self.params.index[name])
                else:
                    self.counters["param_unknown"] += 1
        elif mid == M.MAVLINK_MSG_ID_PARAM_SET:
            if not self._for_me(m.target_system, m.target_component):
                self.counters["foreign_target"] += 1
                return
            name = _pid(m.param_id)
            if name == HASH_NAME:                      # "stop sending" (MAV_HASH_CHK_EN 1)
                link.param_list.stop()
            elif name in self.params.values:
                value = self.params.from_wire(name, m.param_value, m.param_type)
                if self.params.set(name, value):
                    self.counters["param_sets"] += 1
                self._param_value(link, name, self.params.index[name])
            else:                                      # PX4: console "unknown param", no answer
                self.counters["param_unknown"] += 1
        elif mid == M.MAVLINK_MSG_ID_PING:
            if m.target_system == 0 and m.target_component == 0:
                self.counters["pings_answered"] += 1
                self._send(link, link.codec.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(),
                                                            m.get_srcComponent()))
        elif mid == M.MAVLINK_MSG_ID_SETUP_SIGNING:
            self._setup_signing(m)
        elif mid == M.MAVLINK_MSG_ID_TIMESYNC:
            if m.tc1 == 0:
                self.counters["timesync_answered"] += 1
                self._send(link, link.codec.mav.timesync_encode(self.clock.t_us * 1000, m.ts1))
        elif mid in mission_proto.MESSAGE_IDS:
            self._mission_message(link, m)
        elif mid == M.MAVLINK_MSG_ID_MANUAL_CONTROL:
            if m.target == self.sysid:
                self.ap.manual_control(self.t_s, nv.sticks_from_manual_control(m.x, m.y, m.z, m.r))
            else:
                self.counters["foreign_target"] += 1
        elif mid == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            self._set_position_target(m, global_int=True)
        elif mid == M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            # MAVLink FTP is not implemented (and not advertised): every request gets a NAK
            # "UnknownCommand", so clients (MAVProxy's parameter fetch) fall back at once
            if m.target_system in (self.sysid, 0) and m.target_component in (self.compid, 0):
                req = bytes(m.payload)
                seq = int.from_bytes(req[0:2], "little")
                nak = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, req[2], 129, 1, req[3], 0, 0, 0) + bytes([7])
                self.counters["ftp_nak"] += 1
                self._send(link, link.codec.mav.file_transfer_protocol_encode(
                    0, m.get_srcSystem(), m.get_srcComponent(), list(nak.ljust(251, b"\0"))))
        else:
            self._ignore(mid)

    def _param_value(self, link: Link, name: str, index: int) -> None:
        if name == HASH_NAME:
            value, ptype = self.params.hash_wire_value(), UINT32
        else:
            value, ptype = self.params.wire_value(name), self.params.types[name]
        self._send(link, (M.MAVLink_param_value_message,
                          (name.encode(), value, ptype, len(self.params.names), index & 0xFFFF)))

    def _param_burst(self, link: Link) -> None:
        """The next burst of a PARAM_REQUEST_LIST on ``link`` (params.py)."""
        names = link.param_list.burst(self.params)
        for name in names or ():
            self._param_value(link, name, -1 if name == HASH_NAME else self.params.index[name])
        if link.param_list.next_index is None:
            link.param_done = True

    def _ack(self, link: Link, m, command: int, result: int) -> None:
        self._send(link, link.codec.mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(),
                                                           m.get_srcComponent()))

    # ------------------------------------------------------------------ commands
    def _command(self, link: Link, m, cmd: int, p, ts: int, tc: int, frame: int | None = None) -> None:
        ok = (ts == self.sysid or (ts == 0 and cmd in _BROADCAST_OK)) and tc in (self.compid, 0)
        if not ok:
            self.counters["foreign_target"] += 1     # PX4 main: no answer at all
            return
        self.counters["commands"] += 1
        t = self.t_s
        ap = self.ap
        if cmd == CMD_ARM_DISARM:
            force = _f(p[1]) and int(round(p[1])) == FORCE_MAGIC
            if p[0] == 1.0:
                result = ap.arm(t, force)
            elif p[0] == 0.0:
                result = ap.disarm(t, force)
            else:
                result = UNSUPPORTED
        elif cmd == CMD_DO_SET_MODE:
            self._ack(link, m, cmd, ACCEPTED)          # PX4 main's mavlink receiver, at once
            if not (_f(p[0]) and int(p[0]) & wire.FLAG_CUSTOM):
                result = TEMPORARILY_REJECTED
            else:
                result = ap.set_mode(t, wire.mode_from_set_mode(p[1], p[2]))
        elif cmd == CMD_NAV_LAND:
            result = ap.command_mode(t, wire.LAND)
        elif cmd == CMD_NAV_TAKEOFF:
            alt = p[6] - self.geo.origin.alt_m if _f(p[6]) else None
            result = ap.takeoff(t, alt)
        elif cmd == CMD_NAV_RTL:
            result = ap.command_mode(t, wire.RTL)
        elif cmd in _NAV_COMMANDS:
            result = self._nav_command(link, m, cmd, p, frame)
            if result is None:
                return
        elif cmd == CMD_DO_FLIGHTTERMINATION:
            if _f(p[0]) and p[0] > 0.5 and ap.armed:
                ap._disarm(t, "flight termination")
                result = ACCEPTED
            else:
                result = DENIED
        elif cmd == CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p[0], p[1])
        elif cmd == CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if _f(p[0]) else -1
            if mid in STREAMABLE:
                self._ack(link, m, cmd, ACCEPTED)
                iv = link.interval_us.get(mid, -1)
                self._send(link, link.codec.mav.message_interval_encode(mid, iv))
                return
            result = FAILED
        elif cmd in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_GET_HOME_POSITION):
            if cmd == CMD_REQUEST_MESSAGE:
                mid = int(p[0]) if _f(p[0]) else -1
            elif cmd == CMD_GET_HOME_POSITION:
                mid = HOME_POSITION
            else:
                mid = AUTOPILOT_VERSION if p[0] == 1.0 else -1
            if mid in REQUESTABLE:
                link.sent_once.discard(mid)            # a request sends it again
                msg = self._build(mid, link)
                if msg is not None:
                    self._ack(link, m, cmd, ACCEPTED)
                    self._send(link, msg)
                    return
            result = DENIED
        else:
            self.counters["unsupported_commands"] += 1
            result = UNSUPPORTED
        self._ack(link, m, cmd, result)

    def _power_on(self) -> None:
        """The vehicle at its start, its autopilot and telemetry model, as at power-on
        (the constructor and :meth:`reboot`)."""
        cfg = self.cfg
        yaw0 = wire.yaw_enu_from_yaw_ned(math.radians(cfg.sitl.initial_heading_ned_deg))
        self.vehicle = make_vehicle(cfg, yaw0)
        self._vadvance = getattr(self.vehicle, "advance", None)
        self.ap = Autopilot(cfg, self.vehicle, self.params.values)
        self.telemetry = TelemetryModel(cfg.sitl.noise, self.clock.dt_s)
        # the telemetry model keeps a history only with a reporting delay
        self.telemetry.attach(self.vehicle)
        self._record = self.telemetry.record if self.telemetry.delay_steps else None

    def reboot(self) -> None:
        """PREFLIGHT_REBOOT_SHUTDOWN(1) while disarmed: the autopilot restarts as PX4 SITL's
        does. Boot time starts from zero again, the vehicle is back at its start (on the
        ground at the origin), the stream schedules and sequence numbers start again, the
        parameters (and the stored mission and fence, PX4's dataman) are kept, signing is
        kept; clients see time_boot_ms go back and reconnect. (The runner re-anchors its
        pacing on the reset clock; ``reboots`` counts them.)"""
        cfg = self.cfg
        mission_store = self.ap.mp
        mission_store.state = mission_proto.IDLE
        self.clock.k = 0
        self._power_on()
        self.ap.mp = mission_store
        self._apply_attitude_gains()
        for link in self.links.values():
            link.interval_us = dict(link.default_interval_us)
            link.next_us = {mid: 0 for mid in link.interval_us}
            link.next_min = 0
            link.codec.mav.seq = 0
        self._snap_k = -1
        self._next_due = 0
        self._due_k = 0
        self._ev_sent = 0
        self._mission_next_us = 0
        self._mission_seq_sent = -1
        self.reboots += 1
        self.pos_sample_ms = None

    # ------------------------------------------------------------------ missions, go-to
    def _mission_message(self, link: Link, m) -> None:
        """One mission-protocol message: plant_sitl/mission.py answers, on this link."""
        self._mission_link = link.name
        for name, args in self.ap.mp.handle(self.t_s, m):
            if name == "set_current":
                self.ap.set_mission_current(args[0])
                self._mission_current(link)
            else:
                self._send(link, getattr(link.codec.mav, name)(*args))
        self._mission_events()

    def _mission_events(self) -> None:
        for sev, text in self.ap.mp.events:
            self.ap._event(self.t_s, sev, text)
        self.ap.mp.events.clear()

    def _mission_current(self, link: Link) -> None:
        """MISSION_CURRENT now (a change), built as the 1 Hz stream builds it (streams.py)."""
        self._send(link, streams.build(self, MISSION_CURRENT, link))

    def _mission_io(self, now_us: int) -> None:
        """After an autopilot tick: the transfer's retries and timeouts; MISSION_ITEM_REACHED
        at once (then 10 more times at 1 Hz); MISSION_CURRENT at once on a change (at 1 Hz it
        is a stream of each link, streams.py)."""
        ap = self.ap
        link = self.links[self._mission_link]
        for name, args in ap.mp.tick(now_us * 1e-6):
            self._send(link, getattr(link.codec.mav, name)(*args))
        self._mission_events()
        links = [lk for lk in self.links.values() if not lk.quiet]
        if ap.nav.reached_events:
            for seq in ap.nav.reached_events:
                for lk in links:
                    self._send(lk, lk.codec.mav.mission_item_reached_encode(seq))
            ap.nav.reached_events.clear()
            self._reached_repeats = 0
        if ap.nav.seq != self._mission_seq_sent:
            self._mission_seq_sent = ap.nav.seq
            for lk in links:
                self._mission_current(lk)
        if now_us >= self._mission_next_us:
            if ap.nav.reached >= 0 and self._reached_repeats < 10:
                for lk in links:
                    self._send(lk, lk.codec.mav.mission_item_reached_encode(ap.nav.reached))
            self._reached_repeats += 1
            self._mission_next_us = now_us + 1_000_000

    def _enu_of(self, lat, lon, alt_amsl):
        """ENU of a command's position (plant_sitl/geo.py); NaN parts are the vehicle's own."""
        x = self.vehicle.x
        e, n = x[0], x[1]
        if _f(lat) and _f(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0:
            e, n, _ = self.ap.proj.enu_from_global(lat, lon, 0.0)
        up = alt_amsl - self.ap.proj.origin.alt_m if _f(alt_amsl) else x[2]
        return (e, n, up)

    def _nav_command(self, link: Link, m, cmd: int, p, frame: int | None):
        """Commands PX4's commander and navigator fly; returns the MAV_RESULT (None: the
        answer has been sent)."""
        ap = self.ap
        t = self.t_s
        if cmd == CMD_DO_REPOSITION:
            # PX4 main takes it as COMMAND_INT in the INT global frames only: MAVSDK 4.1's
            # goto_location sends MAV_FRAME_GLOBAL (0) and is refused as PX4 refuses it
            if frame is not None and frame not in (3, 5, 6):
                return UNSUPPORTED_MAV_FRAME
            if not (_f(p[1]) and int(p[1]) == 1):
                return UNSUPPORTED            # "change mode" not requested, or unknown bits
            yaw = wire.yaw_enu_from_yaw_ned(math.radians(p[3])) if _f(p[3]) else None
            speed = p[0] if _f(p[0]) and p[0] > 0.0 else None
            return ap.reposition(t, self._enu_of(p[4], p[5], p[6]), yaw, speed)
        if cmd == CMD_NAV_LOITER_UNLIM:
            return ap.set_mode(t, wire.HOLD)
        if cmd == CMD_DO_CHANGE_SPEED:
            if not _f(p[1]):
                return DENIED
            if p[1] == -1.0:                  # "no change"
                return ACCEPTED
            return ap.change_speed(t, p[1])   # > 0 sets it, -2 (or 0) back to MPC_XY_CRUISE
        if cmd == CMD_DO_SET_HOME:
            if _f(p[0]) and p[0] == 1.0:
                x = self.vehicle.x
                return ap.set_home((x[0], x[1], x[2]))
            if not (_f(p[4]) and _f(p[5]) and _f(p[6])):
                return DENIED
            return ap.set_home(self._enu_of(p[4], p[5], p[6]))
        if cmd == CMD_DO_ORBIT:
            centre = self._enu_of(p[4], p[5], p[6])
            x = self.vehicle.x
            radius = p[0] if _f(p[0]) else math.hypot(x[0] - centre[0], x[1] - centre[1])
            radius = max(1.0, min(abs(radius), 1000.0))       # MC_ORBIT_RAD_MAX
            speed = p[1] if _f(p[1]) else 1.0
            return ap.orbit(t, centre, radius, speed)
        if cmd == CMD_DO_PAUSE_CONTINUE:
            return ap.pause_continue(t, p[0]) if _f(p[0]) else DENIED
        if cmd == CMD_MISSION_START:
            return ap.mission_start(t, p[0] if _f(p[0]) else NAN)
        if cmd == CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if not _f(p[0]) or p[0] == 0.0:
                return ACCEPTED               # nothing asked of the autopilot
            if p[0] != 1.0:
                return UNSUPPORTED            # shutdown / bootloader: not in this SITL
            if ap.armed:
                return DENIED
            self._ack(link, m, cmd, ACCEPTED)
            self.reboot()
            return None
        return UNSUPPORTED

    def _set_interval(self, link: Link, p_id, p_iv) -> int:
        if not (_f(p_id) and _f(p_iv)):
            return FAILED
        mid, iv = int(p_id), int(p_iv)
        if mid not in STREAMABLE:
            return FAILED
        now = self.clock.t_us
        if iv == -1:
            link.set_interval(mid, None, now)
        elif iv == 0:
            d = link.default_interval_us.get(mid)
            link.set_interval(mid, d, now)
        elif iv > 0:
            link.set_interval(mid, max(iv, self.clock.dt_us), now)
        else:
            return FAILED
        self._reschedule()
        return ACCEPTED

    # ------------------------------------------------------------------ setpoints
    def _set_attitude_target(self, m) -> None:
        if not self._for_me(m.target_system, m.target_component):
            self.counters["foreign_target"] += 1
            return
        mask = m.type_mask
        if mask & 32:                               # THRUST_BODY_SET
            tb = getattr(m, "thrust_body", None)
            if tb is None:
                return self._refuse("thrust_body_missing")
            thrust = -float(tb[2])
        elif mask & 64:                             # THROTTLE_IGNORE: no signal (PX4 #27627)
            return self._refuse("throttle_ignore")
        else:
            thrust = float(m.thrust)
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            return self._refuse("thrust")
        thrust_n = wire.thrust_n_from_norm(thrust, self.cfg.plant)
        if not mask & 128:
            q = tuple(float(c) for c in m.q)
            if not all(map(math.isfinite, q)):
                return self._refuse("q_nonfinite")
            n = wire.qnorm(q)
            if abs(n - 1.0) > 1e-3:
                return self._refuse("q_norm")
            bq = self.telemetry.att_bias_q(self.clock.k)
            if bq is not None:
                # PX4 holds its (biased) estimate q_true b on the target: the truth goes to q b^-1
                q = wire.qmul(q, wire.qconj(bq))
            phi, theta, psi = wire.euler_enu_from_q_ned_frd(q)
            yaw_rate = 0.0
            if not mask & 4:
                if not math.isfinite(m.body_yaw_rate):
                    return self._refuse("yaw_rate")
                yaw_rate = -float(m.body_yaw_rate)  # FRD z down -> paper yaw rate (up)
            sp = Setpoint(SetpointKind.ATTITUDE, att=AttitudeThrustCmd(phi, theta, psi, thrust_n, yaw_rate),
                          thrust_n=thrust_n)
        else:
            if mask & 3:
                return self._refuse("rates_incomplete")
            rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate if not mask & 4 else NAN)
            if not (math.isfinite(rates[0]) and math.isfinite(rates[1])) or \
                    (not mask & 4 and not math.isfinite(rates[2])):
                return self._refuse("rates_nonfinite")
            sp = Setpoint(SetpointKind.RATES, rates_flu=wire.flu_from_frd(rates), thrust_n=thrust_n)
        self._accept_setpoint(m, sp)

    def _set_position_target(self, m, global_int: bool = False) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED 1, BODY_NED 8) and
        SET_POSITION_TARGET_GLOBAL_INT (GLOBAL_INT 5: alt AMSL, GLOBAL_RELATIVE_ALT_INT 6:
        above home, GLOBAL_TERRAIN_ALT_INT 11: above the SITL's flat ground at the origin) as
        PX4's mavlink_receiver takes them: fields ignored by type_mask, position, velocity and
        acceleration in any combination (acceleration alone too), FORCE_SET refused; the
        global position goes through plant_sitl/geo.py."""
        if not self._for_me(m.target_system, m.target_component):
            self.counters["foreign_target"] += 1
            return
        mask = m.type_mask
        frame = m.coordinate_frame
        if frame not in ((5, 6, 11) if global_int else (1, 8)):
            self._refuse("frame")
            name = "GLOBAL_INT" if global_int else "LOCAL_NED"
            self.ap._event(self.t_s, 2, f"SET_POSITION_TARGET_{name}: frame {frame} unsupported")
            return
        if mask & 512:
            return self._refuse("force")
        pos_used = [not mask & b for b in (1, 2, 4)]
        vel_used = [not mask & b for b in (8, 16, 32)]
        acc_used = [not mask & b for b in (64, 128, 256)]
        if frame == 8:
            pos_used = [False] * 3
        if not any(pos_used) and not any(vel_used) and not any(acc_used):
            return self._refuse("nothing_used")
        if global_int:
            if pos_used[0] != pos_used[1]:
                return self._refuse("lat_lon_incomplete")
            if pos_used[0] and not (abs(m.lat_int) <= 900_000_000 and abs(m.lon_int) <= 1_800_000_000):
                return self._refuse("lat_lon_range")
            proj = self.ap.proj
            alt = float(m.alt) + (self.ap.home_global()[2] if frame == 6 else
                                  proj.origin.alt_m if frame == 11 else 0.0)
            n, e = proj.project(m.lat_int * 1e-7, m.lon_int * 1e-7) if pos_used[0] else (NAN, NAN)
            raw_pos = (n, e, proj.origin.alt_m - alt)
        else:
            raw_pos = (m.x, m.y, m.z)
        pos = [float(v) if u else NAN for v, u in zip(raw_pos, pos_used)]
        vel = [float(v) if u else NAN for v, u in zip((m.vx, m.vy, m.vz), vel_used)]
        acc = [float(v) if u else NAN for v, u in zip((m.afx, m.afy, m.afz), acc_used)]
        if any(u and not math.isfinite(v) for v, u in zip(pos + vel + acc, pos_used + vel_used + acc_used)):
            return self._refuse("position_nonfinite")
        if frame == 8:                               # body NED: rotate by the heading
            yaw = wire.yaw_ned_from_yaw_enu(self.vehicle.x[8])
            c, s = math.cos(yaw), math.sin(yaw)
            vx = vel[0] if vel_used[0] else 0.0
            vy = vel[1] if vel_used[1] else 0.0
            vel = [c * vx - s * vy, s * vx + c * vy, vel[2]]
            if any(acc_used):
                ax = acc[0] if acc_used[0] else 0.0
                ay = acc[1] if acc_used[1] else 0.0
                acc = [c * ax - s * ay, s * ax + c * ay, acc[2]]
        yaw = yaw_rate = None
        if not mask & 1024:
            if not math.isfinite(m.yaw):
                return self._refuse("yaw")
            yaw = wire.yaw_enu_from_yaw_ned(float(m.yaw))
        if not mask & 2048:
            if not math.isfinite(m.yaw_rate):
                return self._refuse("yaw_rate")
            yaw_rate = -float(m.yaw_rate)
        sp = Setpoint(SetpointKind.POSITION,
                      pos_enu_m=wire.enu_from_ned(tuple(pos)) if any(pos_used) else None,
                      vel_enu_m_s=wire.enu_from_ned(tuple(vel)) if any(vel_used) else None,
                      yaw_enu_rad=yaw, yaw_rate_rad_s=yaw_rate,
                      acc_enu_m_s2=wire.enu_from_ned(tuple(acc)) if any(acc_used) else None)
        self._accept_setpoint(m, sp)

    def _accept_setpoint(self, m, sp: Setpoint) -> None:
        """A valid setpoint message ``m``: to the autopilot, its stamp to the lockstep check
        (every setpoint message the SITL accepts goes through here)."""
        self.stamps.observe((m.get_srcSystem(), m.get_srcComponent()), m.time_boot_ms,
                            self.clock.time_boot_ms, 1000.0 * self.ap.p["COM_OF_LOSS_T"])
        self.ap.setpoint(self.t_s, sp, m.time_boot_ms)

    # ------------------------------------------------------------------ attitude gains
    def _apply_attitude_gains(self) -> None:
        v = self.params.values
        ac = self.cfg.attitude_controller
        new = dataclasses.replace(
            ac, alpha=tuple(v[f"ATC_ALPHA_{a}"] for a in "RPY"), beta=tuple(v[f"ATC_BETA_{a}"] for a in "RPY"),
            c1=tuple(v[f"ATC_C1_{a}"] for a in "RPY"), c2=tuple(v[f"ATC_C2_{a}"] for a in "RPY"),
            eps=v["ATC_EPS"], rbf=dataclasses.replace(ac.rbf, gamma=v["ATC_RBF_GAMMA"]))
        if self.params.px4_inner:
            new = dataclasses.replace(new, px4=dataclasses.replace(
                ac.px4, **{k: v[k] for k in self.params.px4_inner}))
        self.vehicle.set_attitude_gains(new)

    # ------------------------------------------------------------------ lockstep + report
    def lockstep_engaged(self) -> bool:
        """Valid setpoints arrived within COM_OF_LOSS_T of simulation time, the last of them
        from a client that stamps vehicle time (lockstep.py)."""
        return self.ap.signal_fresh(self.t_s) and self.stamps.lockable()

    def link_counters(self) -> dict:
        return {name: link.codec.counters.as_dict() for name, link in self.links.items()}

    def metrics(self) -> dict:
        out = dict(self.vehicle.stats.as_dict())
        out["sim_time_s"] = self.t_s
        out["diverged"] = not self.vehicle.finite()
        out["counters"] = dict(self.counters)
        out["refused_reasons"] = dict(self.refused_reasons)
        out["ignored_by_id"] = {str(k): v for k, v in self.ignored_by_id.items()}
        out["autopilot"] = dict(self.ap.counters)
        out["links"] = self.link_counters()
        out["lockstep_unstamped_clients"] = {f"{c[0]}/{c[1]}": {"stamp_ms": v[0], "sitl_ms": v[1]}
                                             for c, v in self.stamps.unstamped.items()}
        out["events"] = [(round(e.t_s, 3), e.text) for e in self.ap.events[-200:]]
        return out

    def counters_line(self) -> str:
        parts = [f"t={self.t_s:.2f}s"]
        for name, link in self.links.items():
            c = link.codec.counters
            parts.append(f"{name}: datagrams={c.datagrams} frames_ok={c.frames_ok} bad_crc={c.bad_crc} "
                         f"unknown_id={c.unknown_id} bytes_discarded={c.bytes_discarded} "
                         f"truncated={c.truncated} unsigned_rejected={c.unsigned_rejected} "
                         f"sent={c.sent_frames}")
        parts.append(" ".join(f"{k}={v}" for k, v in self.counters.items()))
        return " | ".join(parts)


_HANDLED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT,
                      M.MAVLINK_MSG_ID_SET_MODE, M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
                      M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
                      M.MAVLINK_MSG_ID_PARAM_REQUEST_READ, M.MAVLINK_MSG_ID_PARAM_SET, M.MAVLINK_MSG_ID_PING,
                      M.MAVLINK_MSG_ID_TIMESYNC, M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
                      M.MAVLINK_MSG_ID_SETUP_SIGNING, M.MAVLINK_MSG_ID_MANUAL_CONTROL,
                      M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT}) | mission_proto.MESSAGE_IDS
_NAV_COMMANDS = frozenset({CMD_DO_REPOSITION, CMD_NAV_LOITER_UNLIM, CMD_DO_ORBIT, CMD_DO_CHANGE_SPEED,
                           CMD_DO_SET_HOME, CMD_DO_PAUSE_CONTINUE, CMD_PREFLIGHT_REBOOT_SHUTDOWN,
                           CMD_MISSION_START})


def _pid(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]
