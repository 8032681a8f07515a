"""plant_sitl/mission.py: PX4's mission protocol, sans-I/O, over a lossy in-memory channel.

A small ground station (the steps and retries of MAVSDK's MissionTransfer: resend what is
unanswered after 0.5 s, give up after 10 resends) talks to the vehicle's MissionProtocol
through a channel that drops and duplicates frames (in order, as UDP on one host delivers
them: PX4 aborts a download on a stale out-of-order request), all in simulated time (anchor:
MAVSDK src/system_tests/mission_transfer_lossy.cpp)."""
import random

import pytest

from offboard.transport.codec import MavCodec
from plant_sitl import mission as mp

VEHICLE, GCS = (1, 1), (245, 190)
DT = 0.01


def _items(n, mission_type=mp.MISSION):
    out = []
    for i in range(n):
        out.append((i, mp.FRAME_GLOBAL_REL_INT, mp.NAV_WAYPOINT, 1 if i == 0 else 0, 1,
                    0.0, 1.5, 0.0, float("nan"), 473977420 + 100 * i, 85455940 - 50 * i,
                    10.0 + i, mission_type))
    return out


class Channel:
    """Frames in flight: each send is dropped with p_drop, duplicated with p_dup, delivered in
    order 20 ms later."""

    def __init__(self, rng, p_drop, p_dup):
        self.rng, self.p_drop, self.p_dup = rng, p_drop, p_dup
        self.q = []
        self.sent = self.dropped = self.duplicated = 0

    def send(self, t, to, buf):
        self.sent += 1
        copies = 0 if self.rng.random() < self.p_drop else 1
        if copies and self.rng.random() < self.p_dup:
            copies, self.duplicated = 2, self.duplicated + 1
        self.dropped += copies == 0
        for _ in range(copies):
            self.q.append((t + 0.02, to, buf))

    def due(self, t):
        now = [x for x in self.q if x[0] <= t]
        self.q = [x for x in self.q if x[0] > t]
        return now


class Gcs:
    """Upload or download with resends (the ground station's side of the protocol): what is
    unanswered for 0.5 s goes again, at most 10 times per step."""
    TIMEOUT, RETRIES = 0.5, 10

    def __init__(self, codec):
        self.c = codec
        self.mav = codec.mav
        self.result = None          # MAV_MISSION_RESULT of an upload, or the downloaded list
        self.retries = 0            # resends in all
        self.step_retries = 0       # resends of the pending message
        self.last_t = 0.0
        self.pending = None

    def _out(self, t, msg):
        if msg is not self.pending:
            self.step_retries = 0
        self.pending = msg
        self.last_t = t
        return [self.c.encode(msg)]

    def upload(self, t, items, mission_type=mp.MISSION):
        self.kind, self.items, self.mt = "up", items, mission_type
        return self._out(t, self.mav.mission_count_encode(*VEHICLE, len(items), mission_type))

    def download(self, t, mission_type=mp.MISSION):
        self.kind, self.mt, self.got, self.count = "down", mission_type, [], None
        return self._out(t, self.mav.mission_request_list_encode(*VEHICLE, mission_type))

    def on(self, t, m):
        name = m.get_type()
        if self.result is not None:
            return []
        if self.kind == "up":
            if name == "MISSION_REQUEST_INT" and m.seq < len(self.items):
                return self._out(t, self.mav.mission_item_int_encode(*VEHICLE, *self.items[m.seq]))
            if name == "MISSION_ACK":
                self.result = m.type
            return []
        if name == "MISSION_ACK":
            self.result = m.type                     # the vehicle ended the download
            return []
        if name == "MISSION_COUNT" and self.count is None:
            self.count = m.count
            if m.count == 0:
                self.result = []
                return self._out(t, self.mav.mission_ack_encode(*VEHICLE, 0, self.mt))
            return self._out(t, self.mav.mission_request_int_encode(*VEHICLE, 0, self.mt))
        if name == "MISSION_ITEM_INT" and self.count is not None and m.seq == len(self.got):
            self.got.append(m)
            if len(self.got) == self.count:
                self.result = self.got
                return self._out(t, self.mav.mission_ack_encode(*VEHICLE, 0, self.mt))
            return self._out(t, self.mav.mission_request_int_encode(*VEHICLE, len(self.got), self.mt))
        return []

    def tick(self, t):
        if self.result is None and t - self.last_t > self.TIMEOUT and self.step_retries < self.RETRIES:
            self.retries += 1
            self.step_retries += 1
            return self._out(t, self.pending)
        return []


def _run(proto, gcs, start, rng, p_drop, p_dup, t_end=30.0):
    vc, gc = MavCodec(*VEHICLE), gcs.c
    up, down = Channel(rng, p_drop, p_dup), Channel(rng, p_drop, p_dup)
    t = 0.0
    for buf in start(t):
        up.send(t, "v", buf)
    while t < t_end and gcs.result is None:
        t += DT
        for _, _, buf in up.due(t):
            for m in vc.decode(buf):
                for name, args in proto.handle(t, m):
                    if name != "set_current":
                        down.send(t, "g", vc.encode(getattr(vc.mav, name)(*args)))
        for name, args in proto.tick(t):
            down.send(t, "g", vc.encode(getattr(vc.mav, name)(*args)))
        for _, _, buf in down.due(t):
            for m in gc.decode(buf):
                for out in gcs.on(t, m):
                    up.send(t, "v", out)
        for out in gcs.tick(t):
            up.send(t, "v", out)
    # let the last ACK land (a duplicate item after completion is ACKed again)
    return t, up, down


@pytest.mark.parametrize("seed", range(8))
def test_upload_and_download_survive_loss_duplicates_and_reordering(seed):
    rng = random.Random(seed)
    proto = mp.MissionProtocol(*VEHICLE)
    items = _items(12)
    gcs = Gcs(MavCodec(*GCS))
    t, up, down = _run(proto, gcs, lambda t: gcs.upload(t, items), rng, 0.25, 0.1)
    assert gcs.result == mp.ACCEPTED, (t, proto.counters, gcs.retries)
    assert t < 20.0
    got = [(i.seq, i.frame, i.command, i.x, i.y, i.z, i.param2) for i in proto.mission]
    assert got == [(i[0], i[1], i[2], i[9], i[10], i[11], i[6]) for i in items]
    assert proto.current_seq == 0 and proto.valid()
    assert up.dropped + down.dropped > 0                     # the channel did lose frames
    # download the same list back through the same channel
    gcs2 = Gcs(MavCodec(*GCS))
    t, _, _ = _run(proto, gcs2, lambda t: gcs2.download(t), rng, 0.25, 0.1)
    assert isinstance(gcs2.result, list), (t, proto.counters)
    assert [(m.seq, m.x, m.y, m.z, m.command, m.frame) for m in gcs2.result] == \
        [(i[0], i[9], i[10], i[11], i[2], i[1]) for i in items]
    assert [m.current for m in gcs2.result] == [1] + [0] * 11


def test_loss_makes_the_vehicle_retry_requests_every_250_ms_of_vehicle_time():
    # GIVEN a MISSION_COUNT and then silence WHEN time passes THEN MISSION_REQUEST_INT 0 goes
    # out again every 250 ms, and after 5 s without a word the transfer ends ("Operation timeout")
    proto = mp.MissionProtocol(*VEHICLE)
    gc, vc = MavCodec(*GCS), MavCodec(*VEHICLE)
    (m,) = vc.decode(gc.encode(gc.mav.mission_count_encode(*VEHICLE, 3, 0)))
    assert proto.handle(10.0, m) == [("mission_request_int_encode", (245, 190, 0, 0))]
    sent = []
    t = 10.0
    while t < 16.0:
        t = round(t + DT, 6)
        sent += [(t, o) for o in proto.tick(t)]
    times = [s[0] for s in sent]
    assert times[0] == pytest.approx(10.26, abs=1e-6)
    assert all(0.25 < b - a <= 0.26 + 1e-9 for a, b in zip(times, times[1:]))
    assert times[-1] <= 15.0 + 1e-9 and proto.state == mp.IDLE
    assert proto.counters["timeouts"] == 1 and (2, "Operation timeout") in proto.events
    assert proto.mission == []                               # nothing replaced


def _msg(fn, *args):
    gc, vc = MavCodec(*GCS), MavCodec(*VEHICLE)
    (m,) = vc.decode(gc.encode(getattr(gc.mav, fn)(*args)))
    return m


def _upload_direct(proto, items, mt=mp.MISSION, t=0.0):
    out = proto.handle(t, _msg("mission_count_encode", *VEHICLE, len(items), mt))
    for it in items:
        if out[-1][0] != "mission_request_int_encode":
            break                                    # refused (an ACK ends the transfer)
        out = proto.handle(t, _msg("mission_item_int_encode", *VEHICLE, *it))
    return out


def test_item_checks_rally_clear_and_set_current_as_px4():
    proto = mp.MissionProtocol(*VEHICLE)
    # an unsupported frame (LOCAL_NED) and an unsupported command end the transfer
    bad = list(_items(1)[0])
    bad[1] = 1
    assert _upload_direct(proto, [tuple(bad)])[-1][1][2] == mp.UNSUPPORTED_FRAME
    bad = list(_items(1)[0])
    bad[2] = 31999
    assert _upload_direct(proto, [tuple(bad)])[-1][1][2] == mp.UNSUPPORTED
    # fence items in a mission, and a polygon with 2 vertices in a fence: MAV_MISSION_ERROR
    bad = list(_items(1)[0])
    bad[2] = mp.FENCE_CIRCLE_IN
    assert _upload_direct(proto, [tuple(bad)])[-1][1][2] == mp.ERROR
    poly = [(i, 5, mp.FENCE_POLY_IN, 0, 1, 2.0, 0, 0, 0, 473977420 + i, 85455940, 0.0, mp.FENCE)
            for i in range(2)]
    assert _upload_direct(proto, poly, mp.FENCE)[-1][1][2] == mp.ERROR
    assert proto.mission == [] and proto.fence == []
    # rally points are not implemented: refused, and the capability bit is not claimed
    out = proto.handle(0.0, _msg("mission_count_encode", *VEHICLE, 1, mp.RALLY))
    assert out == [("mission_ack_encode", (245, 190, mp.UNSUPPORTED, mp.RALLY))]
    # a good mission, a duplicate of its last item after the ACK: ACCEPTED again
    items = _items(3)
    assert _upload_direct(proto, items)[-1] == ("mission_ack_encode", (245, 190, 0, 0))
    assert proto.handle(0.1, _msg("mission_item_int_encode", *VEHICLE, *items[-1]))[-1][1][2] == mp.ACCEPTED
    # MISSION_SET_CURRENT in range -> the navigator's item; out of range -> "Not in list"
    assert proto.handle(0.2, _msg("mission_set_current_encode", *VEHICLE, 2)) == [("set_current", (2,))]
    assert proto.handle(0.2, _msg("mission_set_current_encode", *VEHICLE, 3)) == []
    assert proto.events[-1] == (2, "WPM: WP CURR CMD: Not in list")
    # MISSION_COUNT 0 clears; MISSION_CLEAR_ALL clears and ACKs
    assert proto.handle(0.3, _msg("mission_count_encode", *VEHICLE, 0, 0))[-1][1][2] == mp.ACCEPTED
    assert proto.mission == []
    _upload_direct(proto, items)
    ver = proto.changed[mp.MISSION]
    assert proto.handle(0.4, _msg("mission_clear_all_encode", *VEHICLE, mp.ALL)) == \
        [("mission_ack_encode", (245, 190, 0, mp.ALL))]
    assert proto.mission == [] and proto.changed[mp.MISSION] == ver + 1
    # another system's messages are not for us
    assert proto.handle(0.5, _msg("mission_request_list_encode", 7, 1, 0)) == []
