"""The SITL's side of the mission protocol on its links: plant_sitl/mission.py (sans-I/O)
answers each message, and :class:`MissionLink` sends its answers on the link of the last
transfer, with what the navigator reports: MISSION_ITEM_REACHED at once (then 10 more times at
1 Hz) and MISSION_CURRENT at once on a change (at 1 Hz it is a stream of each link,
streams.py)."""

from __future__ import annotations

from . import streams
from .streams import MISSION_CURRENT


class MissionLink:
    """The mission messages of one SITL server (``srv``)."""

    def __init__(self, srv):
        self.srv = srv
        self.next_us = 0                     # MISSION_ITEM_REACHED repeats at 1 Hz
        self.link_name = "gcs"               # the link of the last mission transfer
        self.seq_sent = -1
        self.reached_repeats = 0

    def message(self, link, m) -> None:
        """One mission-protocol message: plant_sitl/mission.py answers, on this link."""
        srv = self.srv
        self.link_name = link.name
        for name, args in srv.ap.mp.handle(srv.t_s, m):
            if name == "set_current":
                srv.ap.set_mission_current(args[0])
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
