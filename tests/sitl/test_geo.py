"""plant_sitl/geo.py: PX4's azimuthal-equidistant map projection against independent oracles."""
import math

import pytest

from plant_sitl.geo import EARTH_RADIUS_M, MapProjection, distance_bearing

REF = MapProjection(47.397742, 8.545594, 488.0)      # PX4 SITL's default home


def test_one_degree_north_and_the_origin():
    # GIVEN the reference point WHEN projecting it and a point 1 deg north THEN (0, 0) and
    # exactly R pi / 180 north (a meridian is a great circle through the reference)
    assert REF.project(REF.lat_deg, REF.lon_deg) == (0.0, 0.0)
    n, e = REF.project(REF.lat_deg + 1.0, REF.lon_deg)
    assert n == pytest.approx(EARTH_RADIUS_M * math.pi / 180.0, rel=1e-12)   # 111194.93 m
    assert e == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("lat, lon", [(47.4, 8.55), (47.39, 8.50), (47.5, 8.7), (46.0, 7.0),
                                      (47.397742, 9.545594), (40.0, 0.0)])
def test_distance_and_bearing_are_the_great_circle_ones(lat, lon):
    # the azimuthal equidistant projection keeps the distance and the bearing from its centre
    n, e = REF.project(lat, lon)
    d, b = distance_bearing(REF.lat_deg, REF.lon_deg, lat, lon)
    assert math.hypot(n, e) == pytest.approx(d, rel=1e-9, abs=1e-6)
    assert math.atan2(e, n) == pytest.approx(b, abs=1e-9)


@pytest.mark.parametrize("north, east", [(0.0, 0.0), (10.0, -3.0), (-250.0, 1200.0), (5e4, 5e4)])
def test_reproject_inverts_project(north, east):
    lat, lon = REF.reproject(north, east)
    n2, e2 = REF.project(lat, lon)
    assert (n2, e2) == (pytest.approx(north, abs=1e-6), pytest.approx(east, abs=1e-6))


def test_local_frames_and_altitude():
    # NED z is down from the reference altitude, ENU z up; both round trip
    lat, lon, alt = REF.global_from_ned((12.0, -7.0, -30.0))
    assert alt == pytest.approx(518.0)
    assert REF.ned_from_global(lat, lon, alt) == pytest.approx((12.0, -7.0, -30.0), abs=1e-6)
    assert REF.enu_from_global(lat, lon, alt) == pytest.approx((-7.0, 12.0, 30.0), abs=1e-6)
    assert REF.global_from_enu((-7.0, 12.0, 30.0)) == pytest.approx((lat, lon, alt), abs=1e-9)
