"""The streams genuine PX4 sends on each link (GPS_RAW_INT, ESTIMATOR_STATUS, SERVO_OUTPUT_RAW,
SCALED_PRESSURE, VIBRATION, MISSION_CURRENT, POSITION_TARGET_GLOBAL_INT, GPS_GLOBAL_ORIGIN,
CURRENT_MODE ...), their rates, and the consistency of the global messages with
LOCAL_POSITION_NED through GPS_GLOBAL_ORIGIN (the local <-> global conversion itself: test_geo.py)."""
from __future__ import annotations

import collections
import math

import pytest
from pymavlink.dialects.v20 import development as D

from plant_sitl import streams
from plant_sitl.geo import EARTH_RADIUS_M

from .harness import NAN, Harness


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
