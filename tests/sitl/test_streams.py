"""The streams genuine PX4 sends on each link (GPS_RAW_INT, ESTIMATOR_STATUS, SERVO_OUTPUT_RAW,
SCALED_PRESSURE, VIBRATION, MISSION_CURRENT, POSITION_TARGET_GLOBAL_INT, GPS_GLOBAL_ORIGIN,
CURRENT_MODE ...), their rates, and the consistency of the global messages with
LOCAL_POSITION_NED through GPS_GLOBAL_ORIGIN; and the local <-> global conversion
(plant_sitl/geo.py) against vectors computed independently of it."""
from __future__ import annotations

import collections
import math

import pytest
from pymavlink.dialects.v20 import development as D

from plant_sitl import streams
from plant_sitl.geo import EARTH_RADIUS_M, GeoOrigin, LocalGeo

from .harness import NAN, Harness

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)            # PX4 SITL's default home


# ------------------------------------------------------------------------------ geo

def _haversine_m(lat1, lon1, lat2, lon2):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(a))


def _bearing_rad(lat1, lon1, lat2, lon2):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    return math.atan2(math.sin(dl) * math.cos(p2),
                      math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))


def test_north_along_the_meridian_is_exact():
    g = LocalGeo(ORIGIN)
    lat, lon, alt = g.global_from_ned((1000.0, 0.0, -12.5))
    assert lat == pytest.approx(ORIGIN.lat_deg + math.degrees(1000.0 / EARTH_RADIUS_M), abs=1e-12)
    assert lon == pytest.approx(ORIGIN.lon_deg, abs=1e-12)
    assert alt == pytest.approx(500.5)                  # z down: 12.5 m above the origin
    # 1 degree of latitude on PX4's sphere: 2 pi R / 360 = 111 194.93 m
    n, e, d = g.ned_from_global(ORIGIN.lat_deg + 1.0, ORIGIN.lon_deg, ORIGIN.alt_m)
    assert n == pytest.approx(111194.93, abs=0.01) and e == pytest.approx(0.0, abs=1e-6) and d == 0.0


@pytest.mark.parametrize("ned", [(0.0, 100.0, 0.0), (-250.0, 730.0, 3.0), (5000.0, -5000.0, 0.0),
                                 (0.01, -0.02, 0.0)])
def test_distance_and_bearing_from_the_origin_are_kept(ned):
    """The azimuthal equidistant projection keeps distance and bearing from the origin:
    checked with the haversine formula, independently of geo.py."""
    g = LocalGeo(ORIGIN)
    lat, lon, _ = g.global_from_ned(ned)
    dist = math.hypot(ned[0], ned[1])
    assert _haversine_m(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon) == pytest.approx(dist, abs=1e-6)
    assert _bearing_rad(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon) == pytest.approx(
        math.atan2(ned[1], ned[0]), abs=1e-9 / min(1.0, dist))   # float resolution of degrees
    back = g.ned_from_global(lat, lon, ORIGIN.alt_m - ned[2])
    assert back == pytest.approx(ned, abs=1e-6)


def test_a_bad_origin_is_refused():
    with pytest.raises(ValueError, match="origin"):
        LocalGeo(GeoOrigin(91.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="origin"):
        LocalGeo(GeoOrigin(NAN, 0.0, 0.0))


# ------------------------------------------------------------------------------ streams

class RawHarness(Harness):
    """Keeps every frame the SITL sends, decoded with pymavlink's development dialect (which
    has CURRENT_MODE, 436, that its common dialect lacks), with the time it left."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.frames: list[tuple[float, str, object]] = []
        self._dev = {"offboard": D.MAVLink(None), "gcs": D.MAVLink(None)}

    def drain(self) -> None:
        t = self.srv.t_s
        for link, buf in self.srv.pop_out():
            for m in self.cli[link].decode(buf):
                self.last[(link, m.get_type())] = m
            self.frames.append((t, link, self._dev[link].decode(bytearray(buf))))

    def of_raw(self, name, link="offboard", since=0.0):
        return [(t, m) for t, lk, m in self.frames if lk == link and t >= since and m.get_type() == name]


@pytest.fixture(scope="module")
def flight():
    h = RawHarness()
    h.run(4.5)
    h.arm()                                             # in Hold on the ground: take off
    h.cmd(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
    h.run(7.0)
    # a ground station appears on the GCS link at 7 s
    h.send(h.cli["gcs"].mav.heartbeat_encode(6, 8, 0, 0, 4, 3), link="gcs")
    h.run(20.0)
    assert h.srv.ap.armed and h.srv.vehicle.x[2] > 2.0
    return h


def _rates(h, link, t0, t1):
    c = collections.Counter(m.get_msgId() for t, lk, m in h.frames if lk == link and t0 <= t < t1)
    return {mid: n / (t1 - t0) for mid, n in c.items()}


@pytest.mark.parametrize("link,table", [("offboard", streams.ONBOARD_RATES_HZ), ("gcs", streams.GCS_RATES_HZ)])
def test_each_link_sends_its_px4_set_at_its_rates(flight, link, table):
    r = _rates(flight, link, 10.0, 20.0)
    for mid, hz in table.items():
        if mid == streams.GPS_GLOBAL_ORIGIN:            # on change only: once (below)
            continue
        assert r.get(mid, 0.0) == pytest.approx(hz, abs=max(0.11, 0.03 * hz)), (link, mid)
    for mid in (streams.GPS_RAW_INT, streams.ESTIMATOR_STATUS, streams.SERVO_OUTPUT_RAW,
                streams.VIBRATION, streams.MISSION_CURRENT, streams.POSITION_TARGET_GLOBAL_INT,
                streams.CURRENT_MODE):
        assert r.get(mid, 0.0) > 0.0, (link, mid)


def test_gps_global_origin_once_per_link_and_again_on_request(flight):
    h = flight
    for link in ("offboard", "gcs"):
        (o,) = [m for _, m in h.of_raw("GPS_GLOBAL_ORIGIN", link)]
        assert (o.latitude, o.longitude, o.altitude) == (473977420, 85455940, 488000)
    h.cmd(512, float(streams.GPS_GLOBAL_ORIGIN), NAN, NAN, NAN, NAN, NAN, NAN)
    assert len(h.of_raw("GPS_GLOBAL_ORIGIN")) == 2
    ack = h.of_raw("COMMAND_ACK")[-1][1]
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (512, 0, 245, 191)


def test_gps_has_a_3d_fix_and_the_global_messages_agree_with_local_through_the_origin(flight):
    h = flight
    o = h.of_raw("GPS_GLOBAL_ORIGIN")[0][1]
    lat0, lon0, alt0 = o.latitude * 1e-7, o.longitude * 1e-7, o.altitude * 1e-3

    def local(lat_e7, lon_e7, alt_m):
        # independent of geo.py: small-offset equirectangular about the origin (error far
        # below a millimetre over these tens of metres)
        n = math.radians(lat_e7 * 1e-7 - lat0) * EARTH_RADIUS_M
        e = math.radians(lon_e7 * 1e-7 - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        return n, e, alt0 - alt_m

    lpn = {m.time_boot_ms: m for _, m in h.of_raw("LOCAL_POSITION_NED")}
    gpi = h.of_raw("GLOBAL_POSITION_INT")
    gps = h.of_raw("GPS_RAW_INT")
    assert len(gps) > 100 and len(gpi) > 500
    worst = 0.0
    for _, m in gpi:
        ref = lpn.get(m.time_boot_ms)
        if ref is None:
            continue
        n, e, d = local(m.lat, m.lon, m.alt * 1e-3)
        worst = max(worst, math.dist((n, e, d), (ref.x, ref.y, ref.z)))
        assert m.relative_alt * 1e-3 == pytest.approx(-ref.z, abs=0.001)
    for t, m in gps:
        assert m.fix_type == 3 and m.satellites_visible >= 6
        ref = max((r for r in h.of_raw("LOCAL_POSITION_NED") if r[0] <= t), key=lambda r: r[0])[1]
        n, e, d = local(m.lat, m.lon, m.alt * 1e-3)
        dt = t - ref.time_boot_ms * 1e-3                # the local sample can be one period older
        pred = (ref.x + ref.vx * dt, ref.y + ref.vy * dt, ref.z + ref.vz * dt)
        worst = max(worst, math.dist((n, e, d), pred))
    assert worst < 0.5, worst
    alts = [m.alt for _, m in gps]
    assert max(alts) - min(alts) > 2000                 # the climb to 2.5 m shows (mm)


def test_navigator_setpoint_estimator_servo_mode(flight):
    h = flight
    hold = [m for t, m in h.of_raw("POSITION_TARGET_GLOBAL_INT", since=15.0)]
    assert hold and all(m.coordinate_frame == 5 for m in hold)
    assert hold[-1].alt == pytest.approx(488.0 + 2.5, abs=0.05)      # MIS_TAKEOFF_ALT, AMSL
    assert not h.of_raw("POSITION_TARGET_GLOBAL_INT", since=0.0)[0][0] < 4.5   # none before arming
    est = h.of_raw("ESTIMATOR_STATUS")[-1][1]
    assert est.flags == streams.EKF_FLAGS == 895
    servo = [m for t, m in h.of_raw("SERVO_OUTPUT_RAW")]
    assert servo[0].servo1_raw == 900                                  # disarmed at boot
    assert 1400 < servo[-1].servo1_raw < 1600 and servo[-1].servo5_raw == 900   # hovering
    sp = h.of_raw("SCALED_PRESSURE")[-1][1]
    assert sp.press_abs == pytest.approx(955.5, abs=0.3) and sp.temperature == 1181
    mc = h.of_raw("MISSION_CURRENT")[-1][1]
    assert (mc.seq, mc.total, mc.mission_state, mc.mission_mode) == (0, 65535, 1, 2)
    cm = h.of_raw("CURRENT_MODE")[-1][1]
    assert cm.custom_mode == cm.intended_custom_mode == 0x03040000      # Hold
