"""The companion side of one MAVLink link, sans-I/O.

``receive_datagram(data, now) -> [Event]``, ``handle_timer(now) -> [Event]``,
``datagrams_to_send(now) -> [bytes]`` and ``next_deadline()``: the caller owns the socket
and the clock, this class owns the protocol:

* its own HEARTBEAT at ``heartbeat_period_s`` as an onboard controller (type 18
  MAV_TYPE_ONBOARD_CONTROLLER, autopilot 8 MAV_AUTOPILOT_INVALID; the codec's ids, normally
  compid 191 MAV_COMP_ID_ONBOARD_COMPUTER), starting with the first call;
* the autopilot's heartbeat (component ``target_component``, system ``target_system`` or the
  first one heard when 0): mode and armed changes as events, :class:`LinkLost` once the
  heartbeat has been missing for ``link_lost_s`` and :class:`LinkRegained` when it returns.
  A heartbeat is missing from the moment it is due, ``autopilot_heartbeat_period_s`` (PX4: 1 s
  on every link) after the last one: the link is lost ``period + link_lost_s`` after the last
  heartbeat, so at 3 s it takes three lost in a row, not two (at 10 % packet loss two in a row
  happen about once a minute);
* command transactions (COMMAND_LONG -> COMMAND_ACK): retransmission with the confirmation
  counter after ``timeout_s``, multiplied by ``backoff`` each time, ``retries`` times; an
  IN_PROGRESS ACK extends the wait; with ``verdict_window_s`` > 0 the verdict is the *last*
  ACK within that window after the first one (PX4 main answers DO_SET_MODE twice: ACCEPTED
  at once, then the commander's real verdict); ACKs of a finished transaction are counted
  as duplicates and ignored. ACKs addressed to another system/component are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from .. import px4_modes
from ..transport.codec import MavCodec
from .events import (Armed, CommandResult, Disarmed, Event, HeartbeatSeen, LinkLost,
                     LinkRegained, Message, ModeChanged, StatusText)

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_RESULT_IN_PROGRESS = 5
SESSION_MESSAGE_IDS = frozenset({0, 77, 253})   # HEARTBEAT, COMMAND_ACK, STATUSTEXT: read here
_IN_PROGRESS_EXTRA_S = 3.0     # MAVSDK waits 3 s more after IN_PROGRESS


@dataclass(frozen=True)
class SessionConfig:
    target_system: int = 0            # 0: the first autopilot heard
    target_component: int = 1         # MAV_COMP_ID_AUTOPILOT1
    heartbeat_period_s: float = 1.0
    link_lost_s: float = 3.0
    autopilot_heartbeat_period_s: float = 1.0   # PX4 sends HEARTBEAT at 1 Hz on every link


@dataclass(slots=True)
class _Transaction:
    command: int
    params: list
    cur_timeout: float          # the next attempt's wait for an ACK (x backoff per attempt)
    retries: int
    backoff: float
    window_s: float
    attempts: int = 0
    deadline: float = math.inf
    acks: list = field(default_factory=list)
    verdict_at: Optional[float] = None
    verdict: Optional[int] = None


class MavlinkSession:
    def __init__(self, codec: MavCodec, config: SessionConfig = SessionConfig()):
        self.codec = codec
        self.mav = codec.mav
        self.cfg = config
        self.target_system = config.target_system
        self.target_component = config.target_component
        self._out: list[bytes] = []
        self._tx: dict[int, _Transaction] = {}
        self._next_hb: Optional[float] = None
        self.last_heartbeat_at: Optional[float] = None
        self.heartbeats = 0
        self.mode: Optional[px4_modes.Px4Mode] = None
        self.armed: Optional[bool] = None
        self.link_lost = False
        self.duplicate_acks = 0
        self.stray_acks = 0
        self._chunks: dict[int, tuple[int, list[str]]] = {}   # id -> (severity, chunks)

    # ------------------------------------------------------------------ sending
    def send(self, msg) -> None:
        """Queue one pymavlink message (encoded now, with this link's sequence number)."""
        self._out.append(self.codec.encode(msg))

    def send_frame(self, frame: bytes) -> None:
        """Queue one frame already encoded on this link's codec (its sequence number taken)."""
        self._out.append(frame)

    def send_command(self, command: int, params, now: float, *, timeout_s: float = 0.5,
                     retries: int = 3, backoff: float = 1.5, verdict_window_s: float = 0.0) -> None:
        """Start a COMMAND_LONG transaction; its verdict comes back as a CommandResult.
        A transaction already open for the same command is replaced (its result is lost)."""
        p = [float(v) for v in params] + [math.nan] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("COMMAND_LONG has 7 parameters")
        tx = _Transaction(int(command), p, timeout_s, retries, backoff, verdict_window_s)
        self._tx[tx.command] = tx
        self._transmit(tx, now)

    def _transmit(self, tx: _Transaction, now: float) -> None:
        self.send(self.mav.command_long_encode(self.target_system, self.target_component,
                                               tx.command, min(tx.attempts, 255), *tx.params))
        tx.attempts += 1
        tx.deadline = now + tx.cur_timeout
        tx.cur_timeout *= tx.backoff

    def datagrams_to_send(self, now: float) -> list[bytes]:
        if self._next_hb is None:
            self._heartbeat(now)
        out, self._out = self._out, []
        return out

    def _heartbeat(self, now: float) -> None:
        self.send(self.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
                                            0, 0, MAV_STATE_ACTIVE))
        self._next_hb = now + self.cfg.heartbeat_period_s

    # ------------------------------------------------------------------ timers
    def next_deadline(self) -> Optional[float]:
        t = self._next_hb
        if self.last_heartbeat_at is not None and not self.link_lost:
            u = self._link_lost_at()
            if t is None or u < t:
                t = u
        for tx in self._tx.values():
            u = tx.verdict_at if tx.verdict_at is not None else tx.deadline
            if t is None or u < t:
                t = u
        return t

    def _link_lost_at(self) -> float:
        """When the heartbeat will have been missing for ``link_lost_s`` (it is due one
        autopilot heartbeat period after the last)."""
        return self.last_heartbeat_at + (self.cfg.autopilot_heartbeat_period_s + self.cfg.link_lost_s)

    def handle_timer(self, now: float) -> list[Event]:
        ev: list[Event] = []
        if self._next_hb is None or now >= self._next_hb:
            self._heartbeat(now)
        for cmd, tx in list(self._tx.items()):
            if tx.verdict_at is not None:
                if now >= tx.verdict_at:
                    del self._tx[cmd]
                    ev.append(CommandResult(now, cmd, tx.verdict, tx.attempts, tuple(tx.acks)))
            elif now >= tx.deadline:
                if tx.attempts <= tx.retries:
                    self._transmit(tx, now)
                else:
                    del self._tx[cmd]
                    ev.append(CommandResult(now, cmd, None, tx.attempts, tuple(tx.acks)))
        if (self.last_heartbeat_at is not None and not self.link_lost
                and now >= self._link_lost_at()):   # the same sum as next_deadline
            self.link_lost = True
            ev.append(LinkLost(now, now - self.last_heartbeat_at))
        return ev

    # ------------------------------------------------------------------ receiving
    def receive_datagram(self, data: bytes, now: float) -> list[Event]:
        ev: list[Event] = []
        for m in self.codec.decode(data):
            self._on_message(m, now, ev)
        return ev

    def _on_message(self, m, now: float, ev: list) -> None:
        sysid = m.get_srcSystem()
        compid = m.get_srcComponent()
        mid = m.get_msgId()
        if mid == 0:                                   # HEARTBEAT
            if compid != self.target_component:
                return
            if self.target_system == 0:
                if m.type == MAV_TYPE_ONBOARD_CONTROLLER or m.autopilot == MAV_AUTOPILOT_INVALID:
                    return                             # another companion, not an autopilot
                self.target_system = sysid
            if sysid != self.target_system:
                return
            self._on_heartbeat(m, now, ev)
            return
        if self.target_system == 0 or sysid != self.target_system:
            return
        if mid == 77:                                  # COMMAND_ACK
            if compid == self.target_component:
                self._on_ack(m, now, ev)
            return
        if mid == 253:                                 # STATUSTEXT (MAVLink 2 chunks joined)
            self._on_statustext(m, now, ev)
            return
        ev.append(Message(now, m))

    def _on_statustext(self, m, now: float, ev: list) -> None:
        """A full 50-character chunk may be followed by more with the same ``id`` (PX4 numbers
        its texts per link from 0, so id 0 is chunked too); a shorter chunk ends the text, and
        so does the next text's first chunk (a text of exactly 50 or 100 characters has no
        terminating chunk)."""
        text = m.text.decode("utf-8", "replace") if isinstance(m.text, bytes) else m.text
        text = text.rstrip("\x00")
        sid = getattr(m, "id", 0) or 0
        for other in [k for k in self._chunks if k != sid]:
            sev, parts = self._chunks.pop(other)
            ev.append(StatusText(now, sev, "".join(parts)))
        sev, parts = self._chunks.pop(sid, (int(m.severity), []))
        parts.append(text)
        if len(text) >= 50 and len(parts) < 32:
            self._chunks[sid] = (sev, parts)           # more chunks may follow
            return
        ev.append(StatusText(now, sev, "".join(parts)))

    def _on_heartbeat(self, m, now: float, ev: list) -> None:
        first = self.heartbeats == 0
        self.heartbeats += 1
        self.last_heartbeat_at = now
        if self.link_lost:
            self.link_lost = False
            ev.append(LinkRegained(now))
        mode = px4_modes.heartbeat_mode(m.base_mode, m.custom_mode)
        armed = px4_modes.heartbeat_armed(m.base_mode)
        ev.append(HeartbeatSeen(now, m.get_srcSystem(), m.get_srcComponent(), m.autopilot,
                                m.system_status, mode, armed, first))
        if not first and mode != self.mode:
            ev.append(ModeChanged(now, self.mode, mode))
        self.mode = mode
        if armed != self.armed:
            if self.armed is not None or armed:
                ev.append(Armed(now) if armed else Disarmed(now))
            self.armed = armed

    def _on_ack(self, m, now: float, ev: list) -> None:
        ts, tc = m.target_system, m.target_component
        if (ts not in (0, self.mav.srcSystem)) or (tc not in (0, self.mav.srcComponent)):
            self.stray_acks += 1
            return
        tx = self._tx.get(m.command)
        if tx is None:
            self.duplicate_acks += 1
            return
        tx.acks.append(int(m.result))
        if m.result == MAV_RESULT_IN_PROGRESS:
            if tx.verdict_at is None:
                tx.deadline = now + _IN_PROGRESS_EXTRA_S
            return
        tx.verdict = int(m.result)
        if tx.window_s <= 0.0:
            del self._tx[tx.command]
            ev.append(CommandResult(now, tx.command, tx.verdict, tx.attempts, tuple(tx.acks)))
        elif tx.verdict_at is None:
            tx.verdict_at = now + tx.window_s
