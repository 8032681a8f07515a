"""The SITL's links and what goes out on them.

:class:`Link` is one MAVLink link: its codec (sequence, signing, counters), its stream table
and its output queue. :class:`LinkOutput` keeps the stream schedule of every link of a
:class:`plant_sitl.server.SitlServer` (drift-free, missed periods skipped, never a burst; a
PARAM_REQUEST_LIST paced as a stream, params.py) and sends the autopilot's events as
STATUSTEXT in PX4's chunks; :class:`MissionLink` the mission protocol's answers and reports.
The messages themselves are built in streams.py.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M

from offboard.transport.codec import MavCodec

from . import streams
from .framing import FastEncoder
from .params import PARAM_LIST, ListSender, param_burst
from .streams import HEARTBEAT, LOCAL_POSITION_NED, MISSION_CURRENT

STATUSTEXT_MAX_CHARS = 126      # PX4's mavlink_log.text is char[127], NUL-terminated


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


class LinkOutput:
    """The stream schedule and STATUSTEXT of every link of one SITL server (``srv``)."""

    def __init__(self, srv):
        self.srv = srv
        self.next_due = 0
        self.due_k = 0                       # the step count at which next_due is reached
        self.ev_sent = 0                     # the autopilot's events sent as STATUSTEXT

    def restart(self) -> None:
        """At a reboot: every link's streams at their defaults from time 0, sequence 0."""
        for link in self.srv.links.values():
            link.interval_us = dict(link.default_interval_us)
            link.next_us = {mid: 0 for mid in link.interval_us}
            link.next_min = 0
            link.codec.mav.seq = 0
        self.next_due = 0
        self.due_k = 0
        self.ev_sent = 0

    def flush_events(self) -> None:
        # as PX4 (v1.13+, mavlink/streams/STATUSTEXT.hpp): the log text (char[127] in
        # PX4's mavlink_log, so at most 126 characters) goes out in 50-character chunks with
        # the same ``id`` and chunk_seq 0, 1, ...; the id counts every message sent on the link,
        # from 0; a text that is not a multiple of 50 long ends with its NUL padding
        srv = self.srv
        for ev in srv.ap.events[self.ev_sent:]:
            text = ev.text.encode()[:STATUSTEXT_MAX_CHARS]
            srv.counters["statustexts"] += 1
            for link in srv.links.values():
                sid = link.statustext_id
                link.statustext_id = (sid + 1) & 0xFFFF
                for seq, i in enumerate(range(0, len(text), 50)):
                    srv._send(link, (M.MAVLink_statustext_message,
                                     (ev.severity, text[i:i + 50], sid, seq)))
        self.ev_sent = len(srv.ap.events)

    def emit_streams(self) -> None:
        srv = self.srv
        now = srv.clock.t_us
        nxt = math.inf
        for link in srv.links.values():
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
                        param_burst(srv, link)
                    else:
                        msg = streams.message(srv, mid, link)
                        if msg is not None:              # None: nothing to say (streams.py)
                            srv._send(link, msg)
                        if mid == LOCAL_POSITION_NED and link.name == "offboard":
                            srv.pos_sample_ms = srv.clock.time_boot_ms
                            srv._record_truth()
                if t_next < lmin:
                    lmin = t_next
            if link.param_done:
                link.param_done = False
                link.set_interval(PARAM_LIST, None, now)
                lmin = link.next_min
            link.next_min = lmin
            if lmin < nxt:
                nxt = lmin
        self.next_due = nxt
        self.due_k = srv.clock.first_step_at_or_after_us(nxt)

    def reschedule(self) -> None:
        srv = self.srv
        self.next_due = min((t for link in srv.links.values() for t in link.next_us.values()),
                            default=math.inf)
        self.due_k = srv.clock.first_step_at_or_after_us(self.next_due)


class MissionLink:
    """The mission protocol on the links of one SITL server (``srv``): plant_sitl/mission.py
    (sans-I/O) answers each message, sent on the link of the last transfer, with what the
    navigator reports: MISSION_ITEM_REACHED at once (then 10 more times at 1 Hz) and
    MISSION_CURRENT at once on a change (at 1 Hz it is a stream of each link, streams.py)."""

    def __init__(self, srv):
        self.srv = srv
        self.next_us = 0                     # MISSION_ITEM_REACHED repeats at 1 Hz
        self.link_name = "gcs"               # the link of the last mission transfer
        self.seq_sent = -1
        self.reached_repeats = 0

    def restart(self) -> None:
        """At a reboot: MISSION_ITEM_REACHED's 1 Hz repeat from time 0, MISSION_CURRENT sent
        again at once."""
        self.next_us = 0
        self.seq_sent = -1

    def message(self, link, m) -> None:
        """One mission-protocol message: plant_sitl/mission.py answers, on this link."""
        srv = self.srv
        self.link_name = link.name
        for name, args in srv.ap.mp.handle(srv.t_s, m):
            if name == "set_current":
                srv.ap.nav.set_current(args[0])
                self.current(link)
            else:
                srv._send(link, getattr(link.codec.mav, name)(*args))
        self.events()

    def events(self) -> None:
        srv = self.srv
        for sev, text in srv.ap.mp.events:
            srv.ap._event(srv.t_s, sev, text)
        srv.ap.mp.events.clear()

    def current(self, link) -> None:
        """MISSION_CURRENT now (a change), built as the 1 Hz stream builds it (streams.py)."""
        self.srv._send(link, streams.build(self.srv, MISSION_CURRENT, link))

    def io(self, now_us: int) -> None:
        """After an autopilot tick: the transfer's retries and timeouts; MISSION_ITEM_REACHED
        at once (then 10 more times at 1 Hz); MISSION_CURRENT at once on a change (at 1 Hz it
        is a stream of each link, streams.py)."""
        srv = self.srv
        ap = srv.ap
        link = srv.links[self.link_name]
        for name, args in ap.mp.tick(now_us * 1e-6):
            srv._send(link, getattr(link.codec.mav, name)(*args))
        self.events()
        links = [lk for lk in srv.links.values() if not lk.quiet]
        if ap.nav.reached_events:
            for seq in ap.nav.reached_events:
                for lk in links:
                    srv._send(lk, lk.codec.mav.mission_item_reached_encode(seq))
            ap.nav.reached_events.clear()
            self.reached_repeats = 0
        if ap.nav.seq != self.seq_sent:
            self.seq_sent = ap.nav.seq
            for lk in links:
                self.current(lk)
        if now_us >= self.next_us:
            if ap.nav.reached >= 0 and self.reached_repeats < 10:
                for lk in links:
                    srv._send(lk, lk.codec.mav.mission_item_reached_encode(ap.nav.reached))
            self.reached_repeats += 1
            self.next_us = now_us + 1_000_000
