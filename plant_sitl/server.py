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

The server steps and dispatches; its jobs are apart: commands (``commands.py``), setpoints
(``setpoint_rx.py``), the parameter protocol (``params.py``), the links' stream schedule,
STATUSTEXT and the mission messages (``links.py``), and every message's content (``streams.py``).

Timestamps on the wire (time_boot_ms, time_usec, TIMESYNC ns) are the simulation's clock;
SYSTEM_TIME.time_unix_usec is ``unix_epoch_us`` (the wall clock at boot) plus simulation time.
"""

from __future__ import annotations

import math
import struct
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from offboard.transport.codec import SIGNING_EPOCH_US, MavCodec

from . import mission as mission_proto
from . import navigator as nv
from . import commands, setpoint_rx, wire
from .autopilot import Autopilot
from .clock import SimClock
from .links import Link, LinkOutput, MissionLink
# the stream tables of each link
from .streams import GCS_RATES_HZ, ONBOARD_RATES_HZ
from .lockstep import StampCheck
from .noise import TelemetryModel
from .params import ParamTable, param_set, request_list, request_read
from .truth import TruthRecorder
from .vehicle_jit import make_vehicle

M = mavlink2


class SitlServer:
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
        self.ping_seq = 0                   # PING's sequence (streams.py)
        self._snap_k = -1
        self._snap = None
        self.output = LinkOutput(self)      # the links' stream schedules, STATUSTEXT
        self._ap_dt = self.ap_every * self.clock.dt_s
        self.reboots = 0
        self.missions = MissionLink(self)   # the mission messages on the links

    def _setup_signing(self, link, m) -> None:
        """PX4: SETUP_SIGNING addressed to us installs the key for every link (PX4 keeps one
        key for all its MAVLink instances, persisted; here for the process's life), with the
        message's initial_timestamp; refused, silently, while armed. An all-zero key turns
        signing off. Whether unsigned frames are then refused stays as started
        (--require-signing, PX4's MAV_SIGN_CFG)."""
        if not self._for_me(m):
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
    def _send(self, link: Link, msg) -> None:
        if msg.__class__ is tuple:          # (message class, field values), streams.message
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
            if k * clock.dt_us >= self.missions.next_us or self.ap.nav.reached_events \
                    or self.ap.mp.state != mission_proto.IDLE:
                self.missions.io(k * clock.dt_us)
        end = k + 1
        if max_steps > 1 and self._record is None:
            end = k - k % ae + ae
            if self.output.due_k < end:
                end = self.output.due_k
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
        clock.k = end
        if self._record is not None:
            self._record(end, self.vehicle)
        self.pos_sample_ms = None
        if len(self.ap.events) > self.output.ev_sent:
            self.output.flush_events()
        if end >= self.output.due_k:                          # clock.t_us >= output.next_due
            self.output.emit_streams()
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
        if len(self.ap.events) > self.output.ev_sent:
            self.output.flush_events()

    def _refuse(self, reason: str) -> None:
        self.counters["refused_setpoints"] += 1
        self.refused_reasons[reason] = self.refused_reasons.get(reason, 0) + 1
        self.ap.counters["refused_setpoints"] += 1

    def _ignore(self, mid: int) -> None:
        self.counters["ignored_messages"] += 1
        self.ignored_by_id[mid] = self.ignored_by_id.get(mid, 0) + 1

    def _for_me(self, m, any_system: bool = True) -> bool:
        """``m`` is addressed to us (or to all: target_system 0 when ``any_system``,
        target_component 0); if not, it is counted as foreign."""
        ts = m.target_system
        if (ts == self.sysid or (any_system and ts == 0)) and m.target_component in (self.compid, 0):
            return True
        self.counters["foreign_target"] += 1
        return False

    def _handle(self, link: Link, m) -> None:
        mid = m.get_msgId()
        handler = _HANDLERS.get(mid)
        if handler is None:
            self._ignore(mid)
            return
        self.counters["handled"] += 1
        handler(self, link, m)

    def _power_on(self) -> None:
        """The vehicle at its start, its autopilot and telemetry model, as at power-on
        (the constructor and :meth:`reboot`)."""
        cfg = self.cfg
        yaw0 = wire.yaw_enu_from_yaw_ned(math.radians(cfg.sitl.initial_heading_ned_deg))
        self.vehicle = make_vehicle(cfg, yaw0)
        self._vadvance = getattr(self.vehicle, "advance", None)
        self.ap = Autopilot(cfg, self.vehicle, self.params.values)
        self.geo = self.ap.proj         # the one local <-> global conversion (plant_sitl/geo.py)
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
        mission_store = self.ap.mp
        mission_store.state = mission_proto.IDLE
        self.clock.k = 0
        self._power_on()
        self.ap.mp = mission_store
        self.params.apply_attitude_gains()
        self.output.restart()
        self._snap_k = -1
        self.missions.restart()
        self.reboots += 1
        self.pos_sample_ms = None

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


def _heartbeat(srv, link, m) -> None:
    link.peer_ids = (m.get_srcSystem(), m.get_srcComponent())


def _ping(srv, link, m) -> None:
    if m.target_system == 0 and m.target_component == 0:
        srv.counters["pings_answered"] += 1
        srv._send(link, link.codec.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(),
                                                   m.get_srcComponent()))


def _timesync(srv, link, m) -> None:
    if m.tc1 == 0:
        srv.counters["timesync_answered"] += 1
        srv._send(link, link.codec.mav.timesync_encode(srv.clock.t_us * 1000, m.ts1))


def _manual_control(srv, link, m) -> None:
    if m.target == srv.sysid:
        srv.ap.manual_control(srv.t_s, nv.sticks_from_manual_control(m.x, m.y, m.z, m.r))
    else:
        srv.counters["foreign_target"] += 1


def _ftp(srv, link, m) -> None:
    """MAVLink FTP is not implemented (and not advertised): every request gets a NAK
    "UnknownCommand", so clients (MAVProxy's parameter fetch) fall back at once."""
    if srv._for_me(m):
        req = bytes(m.payload)
        seq = int.from_bytes(req[0:2], "little")
        # seq + 1, the session, NAK (129), size 1, the request's opcode; data: UnknownCommand
        nak = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, req[2], 129, 1, req[3], 0, 0, 0)
        nak += bytes([7])
        srv.counters["ftp_nak"] += 1
        srv._send(link, link.codec.mav.file_transfer_protocol_encode(
            0, m.get_srcSystem(), m.get_srcComponent(), list(nak.ljust(251, b"\0"))))


def _mission(srv, link, m) -> None:
    srv.missions.message(link, m)


# what each message the SITL handles goes to (any other is counted as ignored, by id)
_HANDLERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat, M.MAVLINK_MSG_ID_PING: _ping,
    M.MAVLINK_MSG_ID_TIMESYNC: _timesync, M.MAVLINK_MSG_ID_MANUAL_CONTROL: _manual_control,
    M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _ftp,
    M.MAVLINK_MSG_ID_SETUP_SIGNING: SitlServer._setup_signing,
    M.MAVLINK_MSG_ID_COMMAND_LONG: commands.command_long,
    M.MAVLINK_MSG_ID_COMMAND_INT: commands.command_int,
    M.MAVLINK_MSG_ID_SET_MODE: commands.set_mode,
    M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: setpoint_rx.attitude_target,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: setpoint_rx.position_target,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: setpoint_rx.position_target_global_int,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: request_list,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: request_read, M.MAVLINK_MSG_ID_PARAM_SET: param_set,
    **{mid: _mission for mid in mission_proto.MESSAGE_IDS},
}
