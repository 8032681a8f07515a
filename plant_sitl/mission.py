"""PX4's MAVLink mission protocol, sans-I/O (time is an argument).

As ``src/modules/mavlink/mavlink_mission.cpp`` of PX4 main does it, for the mission and the
geofence (rally points are not implemented: their uploads are refused with
MAV_MISSION_UNSUPPORTED and their download is empty, and AUTOPILOT_VERSION does not claim
MISSION_RALLY):

* Upload: MISSION_COUNT -> MISSION_REQUEST_INT 0 .. n-1 -> MISSION_ACK ACCEPTED (PX4 adds
  the list's CRC as opaque_id, an extension field pymavlink 2.4.50's dialect lacks: sent as 0;
  the CRC is kept to tell a changed list from the same one). A request not answered within 250 ms (RETRY_TIMEOUT_S) is sent
  again; nothing heard from the partner for 5 s (PROTOCOL_TIMEOUT_S) ends the transfer
  ("Operation timeout"). A MISSION_COUNT again before item 0 re-requests item 0; an item with
  an unexpected seq is ignored; a duplicate of the last item after completion is answered with
  ACCEPTED again. A count of 0 clears. The new list replaces the old one only when complete.
* Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT seq
  (seq or seq - 1 again) -> MISSION_ITEM_INT; MISSION_ACK ends it. Another request list in
  the middle restarts the download for the same partner.
* MISSION_CLEAR_ALL (mission, fence, rally, all) -> MISSION_ACK; MISSION_SET_CURRENT ->
  the navigator's current item (then MISSION_CURRENT); out-of-range -> "Not in list".
* Items are checked as PX4's ``parse_mavlink_mission_item``: global frames (0, 3, 5, 6) for
  navigation items, MAV_FRAME_MISSION (2) for the DO/CONDITION items PX4 knows, any other frame
  MAV_MISSION_UNSUPPORTED_FRAME, any other command MAV_MISSION_UNSUPPORTED; fence or rally items
  in a mission and fence polygons with fewer than 3 vertices MAV_MISSION_ERROR.

Input: pymavlink message objects (``get_msgId``/fields, ``get_srcSystem``/``get_srcComponent``).
Output: ``(name, args)`` pairs, ``name`` a pymavlink ``<name>_encode`` method, ``args`` its
positional arguments; the owner of the link encodes and sends them. One output is not a
message: ``("set_current", (seq,))`` tells the navigator to go on from item ``seq``.
"""

from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

# MAV_MISSION_TYPE
MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255
# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 0, 1, 2, 3, 4, 5
OPERATION_CANCELLED = 15
# MAV_FRAME
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_REL, FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT = 0, 2, 3, 5, 6
GLOBAL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_REL, FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT})
RELATIVE_FRAMES = frozenset({FRAME_GLOBAL_REL, FRAME_GLOBAL_REL_INT})

# MAV_CMD of mission items
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
NAV_LOITER_TO_ALT, NAV_ROI, NAV_VTOL_TAKEOFF, NAV_VTOL_LAND, NAV_DELAY = 31, 80, 84, 85, 93
DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME, DO_LAND_START = 177, 178, 179, 189
FENCE_RETURN, FENCE_POLY_IN, FENCE_POLY_OUT, FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT = 5000, 5001, 5002, 5003, 5004
RALLY_POINT = 5100
FENCE_COMMANDS = frozenset({FENCE_POLY_IN, FENCE_POLY_OUT, FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT})

# what PX4's parse_mavlink_mission_item accepts, by frame kind
_GLOBAL_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF,
                              NAV_LOITER_TO_ALT, NAV_ROI, 201, 195, NAV_VTOL_TAKEOFF, NAV_VTOL_LAND,
                              4501, FENCE_RETURN, RALLY_POINT} | FENCE_COMMANDS)
_MISSION_FRAME_COMMANDS = frozenset({DO_JUMP, NAV_ROI, 201, 42600, 211, DO_CHANGE_SPEED, DO_SET_HOME,
                                     DO_LAND_START, 2003, 203, 204, 205, 1000, 532, 1001, 2000, 2001,
                                     2500, 2501, 200, 206, 260, 214, 530, 534, 3000, NAV_DELAY, NAV_RTL,
                                     196, 197, 112, 114, 187})

MAX_COUNT = {MISSION: 1000, FENCE: 63}          # PX4's dataman sizes (approximately)
RETRY_TIMEOUT_S = 0.25                          # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
PROTOCOL_TIMEOUT_S = 5.0                        # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT

IDLE, GETLIST, SENDLIST = "idle", "getlist", "sendlist"

MSG_MISSION_ITEM, MSG_MISSION_REQUEST_LIST, MSG_MISSION_COUNT = 39, 43, 44
MSG_MISSION_SET_CURRENT, MSG_MISSION_REQUEST, MSG_MISSION_CLEAR_ALL, MSG_MISSION_ACK = 41, 40, 45, 47
MSG_MISSION_REQUEST_INT, MSG_MISSION_ITEM_INT = 51, 73


class Item(NamedTuple):
    """One stored mission or fence item, as MISSION_ITEM_INT carries it (x, y = lat, lon 1e7
    in global frames)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


def _crc(item: Item, prev: int) -> int:
    raw = struct.pack("<BHBffffiif", item.frame, item.command, item.autocontinue, item.param1,
                      item.param2, item.param3, item.param4, item.x, item.y, item.z)
    return zlib.crc32(raw, prev)


def check_item(item: Item) -> int:
    """PX4's verdict on one item (MAV_MISSION_RESULT)."""
    if item.frame in GLOBAL_FRAMES:
        if item.command not in _GLOBAL_COMMANDS:
            return UNSUPPORTED
    elif item.frame == FRAME_MISSION:
        if item.command not in _MISSION_FRAME_COMMANDS:
            return UNSUPPORTED
    else:
        return UNSUPPORTED_FRAME
    if item.mission_type == MISSION and (item.command in FENCE_COMMANDS or item.command == RALLY_POINT):
        return ERROR
    if item.mission_type == FENCE and item.command in (FENCE_POLY_IN, FENCE_POLY_OUT) \
            and int(item.param1 + 0.5) < 3:
        return ERROR
    return ACCEPTED


class MissionProtocol:
    """The mission manager of one vehicle (shared by its links, as PX4's are)."""

    def __init__(self, sysid: int, compid: int):
        self.sysid = sysid
        self.compid = compid
        self.lists: dict[int, list[Item]] = {MISSION: [], FENCE: [], RALLY: []}
        self.crc: dict[int, int] = {MISSION: 0, FENCE: 0, RALLY: 0}
        self.current_seq = 0
        self.state = IDLE
        self.mission_type = MISSION
        self.partner: tuple[int, int] | None = None
        self.transfer_seq = 0
        self.transfer_count = 0
        self._transfer_items: list[Item] = []
        self._transfer_crc = 0
        self._transfer_current = -1
        self.last_sent_t = 0.0
        self.last_recv_t = 0.0
        self.changed = {MISSION: 0, FENCE: 0}      # bumped at every accepted change
        self.events: list[tuple[int, str]] = []    # (MAV_SEVERITY, text): STATUSTEXT
        self.counters = {"uploads": 0, "downloads": 0, "clears": 0, "retries": 0, "timeouts": 0,
                         "rejected_items": 0, "ignored": 0}

    # ------------------------------------------------------------------ helpers
    def _for_me(self, m) -> bool:
        # CHECK_SYSID_COMPID_MISSION: our system, our component, MISSIONPLANNER (190) or all
        return m.target_system == self.sysid and m.target_component in (self.compid, 190, 0)

    def _ack(self, target, result: int, mission_type: int | None = None):
        mt = self.mission_type if mission_type is None else mission_type
        # pymavlink 2.4.50's common dialect has no opaque_id (an extension): it goes out as 0
        return ("mission_ack_encode", (target[0], target[1], result, mt))

    def _request(self, t: float, seq: int):
        self.last_sent_t = t
        return ("mission_request_int_encode", (self.partner[0], self.partner[1], seq, self.mission_type))

    def _critical(self, text: str) -> None:
        self.events.append((2, text))

    def _replace(self, mission_type: int, items: list[Item], crc: int, current: int) -> None:
        self.lists[mission_type] = items
        self.crc[mission_type] = crc
        if mission_type == MISSION:
            self.current_seq = max(0, current)
        if mission_type in self.changed:
            self.changed[mission_type] += 1

    @staticmethod
    def _src(m) -> tuple[int, int]:
        return (m.get_srcSystem(), m.get_srcComponent())

    # ------------------------------------------------------------------ input
    def handle(self, t: float, m) -> list:
        """One received mission-protocol message at vehicle time ``t``; returns what to send."""
        handler = _HANDLERS.get(m.get_msgId())
        if handler is None or not self._for_me(m):
            self.counters["ignored"] += 1
            return []
        return handler(self, t, m)

    def _on_count(self, t, m) -> list:
        src = self._src(m)
        mt = int(getattr(m, "mission_type", MISSION))
        if self.state == IDLE:
            self.last_recv_t = t
            self.partner = src
            self.mission_type = mt
            if mt == RALLY or mt not in MAX_COUNT:
                return [self._ack(src, UNSUPPORTED if mt == RALLY else INVALID)]
            if m.count > MAX_COUNT[mt]:
                return [self._ack(src, NO_SPACE)]
            if m.count == 0:
                self._replace(mt, [], 0, 0)
                self.counters["clears"] += 1
                return [self._ack(src, ACCEPTED)]
            self.state = GETLIST
            self.transfer_seq = 0
            self.transfer_count = int(m.count)
            self._transfer_items = []
            self._transfer_crc = 0
            self._transfer_current = -1
        elif self.state == GETLIST:
            self.last_recv_t = t
            if src != self.partner:
                return [self._ack(src, ERROR, mt)]
            if self.transfer_seq != 0:              # busy, already receiving
                self._critical("WPM: REJ. CMD: Busy")
                return [self._ack(self.partner, ERROR)]
            # our first request was lost: request item 0 again
        else:
            self._critical("WPM: IGN MISSION_COUNT: Busy")
            return [self._ack(src, ERROR, mt)]
        return [self._request(t, self.transfer_seq)]

    def _on_item(self, t, m) -> list:
        src = self._src(m)
        if src != self.partner:
            self._critical("REJ. MIS ITEM: partner id mismatch")
            return []
        mt = int(getattr(m, "mission_type", MISSION))
        if mt != self.mission_type:
            return [self._ack(self.partner, ERROR)]
        if self.state == IDLE:
            if self.transfer_seq == m.seq + 1:      # the GCS lost our last ACK: ACK again
                return [self._ack(self.partner, ACCEPTED)]
            self._critical("IGN MISSION_ITEM: No transfer")
            return [self._ack(self.partner, ERROR)]
        if self.state != GETLIST:
            self._critical("IGN MISSION_ITEM: Busy")
            return [self._ack(self.partner, ERROR)]
        self.last_recv_t = t
        if m.seq != self.transfer_seq:
            return []                               # not the expected item: ignored
        if m.get_msgId() == MSG_MISSION_ITEM_INT:
            x, y = int(m.x), int(m.y)
        else:                                       # float MISSION_ITEM: degrees in x, y
            scale = 1e7 if m.frame in GLOBAL_FRAMES else 1.0
            x, y = int(round(m.x * scale)), int(round(m.y * scale))
        item = Item(int(m.seq), int(m.frame), int(m.command), int(m.current), int(m.autocontinue),
                    float(m.param1), float(m.param2), float(m.param3), float(m.param4), x, y,
                    float(m.z), mt)
        verdict = check_item(item)
        if verdict != ACCEPTED:
            self.counters["rejected_items"] += 1
            self._critical("IGN MISSION_ITEM: Invalid item")
            self.state = IDLE
            return [self._ack(self.partner, verdict)]
        self._transfer_crc = _crc(item, self._transfer_crc)
        self._transfer_items.append(item)
        if item.current:
            self._transfer_current = item.seq
        self.transfer_seq = item.seq + 1
        if self.transfer_seq < self.transfer_count:
            return [self._request(t, self.transfer_seq)]
        # complete: the new list replaces the old one
        if self._transfer_crc != self.crc[mt] or len(self._transfer_items) != len(self.lists[mt]):
            self._replace(mt, list(self._transfer_items), self._transfer_crc, self._transfer_current)
        self.state = IDLE
        self.counters["uploads"] += 1
        return [self._ack(self.partner, ACCEPTED)]

    def _on_request_list(self, t, m) -> list:
        src = self._src(m)
        mt = int(getattr(m, "mission_type", MISSION))
        if self.state == SENDLIST and self.transfer_seq == self.transfer_count:
            self.state = IDLE                       # all sent, the ACK was lost
        if self.state == IDLE or (self.state == SENDLIST and mt == self.mission_type and src == self.partner):
            self.last_recv_t = t
            self.state = SENDLIST
            self.mission_type = mt
            self.partner = src
            self.transfer_seq = 0
            self.transfer_count = len(self.lists.get(mt, ()))
            self.last_sent_t = t
            return [("mission_count_encode", (src[0], src[1], self.transfer_count, mt))]
        self.events.append((6, "Mission download request ignored, already active"))
        return []

    def _on_request(self, t, m) -> list:
        src = self._src(m)
        if src != self.partner:
            self._critical("WPM: REJ. CMD: partner id mismatch")
            return []
        if self.state == IDLE:
            return []                               # PX4 ignores it silently
        if self.state != SENDLIST:
            self._critical("WPM: REJ. CMD: Busy")
            return []
        if int(getattr(m, "mission_type", MISSION)) != self.mission_type:
            return []
        self.last_recv_t = t
        seq = int(m.seq)
        if seq == self.transfer_seq and self.transfer_seq < self.transfer_count:
            self.transfer_seq += 1
        elif seq != self.transfer_seq - 1:
            self.state = IDLE
            self._critical("WPM: REJ. CMD: Req. WP was unexpected")
            return [self._ack(self.partner, ERROR)]
        items = self.lists[self.mission_type]
        if seq >= len(items):
            self.state = IDLE
            return [self._ack(self.partner, ERROR)]
        it = items[seq]
        self.last_sent_t = t
        cur = 1 if (self.mission_type == MISSION and seq == self.current_seq) else 0
        return [("mission_item_int_encode",
                 (self.partner[0], self.partner[1], it.seq, it.frame, it.command, cur, it.autocontinue,
                  it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type))]

    def _on_ack(self, t, m) -> list:
        if self._src(m) != self.partner:
            self._critical("REJ. WP CMD: partner id mismatch")
            return []
        if self.state == SENDLIST and int(getattr(m, "mission_type", MISSION)) == self.mission_type:
            self.last_recv_t = t
            if m.type == ACCEPTED and self.transfer_seq == self.transfer_count:
                self.counters["downloads"] += 1
            self.state = IDLE
        elif self.state == GETLIST and m.type == OPERATION_CANCELLED:
            self.state = IDLE
        return []

    def _on_clear(self, t, m) -> list:
        src = self._src(m)
        if self.state != IDLE:
            self._critical("WPM: IGN CLEAR CMD: Busy")
            return []
        self.last_recv_t = t
        mt = int(getattr(m, "mission_type", MISSION))
        self.mission_type = mt
        if mt not in (MISSION, FENCE, RALLY, ALL):
            return [self._ack(src, ERROR)]
        for kind in ((MISSION, FENCE, RALLY) if mt == ALL else (mt,)):
            self._replace(kind, [], 0, 0)
        self.counters["clears"] += 1
        return [self._ack(src, ACCEPTED)]

    def _on_set_current(self, t, m) -> list:
        if self.state != IDLE:
            self._critical("WPM: IGN WP CURR CMD: Busy")
            return []
        self.last_recv_t = t
        if m.seq < len(self.lists[MISSION]):
            self.current_seq = int(m.seq)
            return [("set_current", (int(m.seq),))]   # for the navigator (not a message)
        self._critical("WPM: WP CURR CMD: Not in list")
        return []

    # ------------------------------------------------------------------ time
    def tick(self, t: float) -> list:
        """Retries and timeouts at vehicle time ``t`` (call it at the autopilot's rate)."""
        if self.state == GETLIST and t - self.last_sent_t > RETRY_TIMEOUT_S:
            self.counters["retries"] += 1
            out = [self._request(t, self.transfer_seq)]
            if t - self.last_recv_t > PROTOCOL_TIMEOUT_S:
                return self._timeout()
            return out
        if self.state != IDLE and t - self.last_recv_t > PROTOCOL_TIMEOUT_S:
            return self._timeout()
        return []

    def _timeout(self) -> list:
        self.counters["timeouts"] += 1
        self._critical("Operation timeout")
        self.state = IDLE
        return []

    # ------------------------------------------------------------------ state for others
    @property
    def mission(self) -> list[Item]:
        return self.lists[MISSION]

    @property
    def fence(self) -> list[Item]:
        return self.lists[FENCE]

    def valid(self) -> bool:
        return len(self.lists[MISSION]) > 0


# the protocol's messages, each to its handler
_HANDLERS = {
    MSG_MISSION_COUNT: MissionProtocol._on_count,
    MSG_MISSION_ITEM: MissionProtocol._on_item, MSG_MISSION_ITEM_INT: MissionProtocol._on_item,
    MSG_MISSION_REQUEST_LIST: MissionProtocol._on_request_list,
    MSG_MISSION_REQUEST: MissionProtocol._on_request,
    MSG_MISSION_REQUEST_INT: MissionProtocol._on_request,
    MSG_MISSION_ACK: MissionProtocol._on_ack, MSG_MISSION_CLEAR_ALL: MissionProtocol._on_clear,
    MSG_MISSION_SET_CURRENT: MissionProtocol._on_set_current,
}
MESSAGE_IDS = frozenset(_HANDLERS)
