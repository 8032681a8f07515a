"""plant_sitl/geo.py: PX4's azimuthal-equidistant map projection against independent oracles
(the haversine distance and the initial bearing, computed here, not with geo.py)."""
import math

import pytest

from plant_sitl.geo import EARTH_RADIUS_M, GeoOrigin, LocalGeo

NAN = float("nan")
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)            # PX4 SITL's default home
REF = LocalGeo(ORIGIN)


def _haversine_m(lat1, lon1, lat2, lon2):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))


def _bearing_rad(lat1, lon1, lat2, lon2):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    return math.atan2(math.sin(dl) * math.cos(p2),
                      math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))


def test_one_degree_north_and_the_origin():
    # GIVEN the reference point WHEN projecting it and a point 1 deg north THEN (0, 0) and
    # exactly R pi / 180 north (a meridian is a great circle through the reference)
    assert REF.project(ORIGIN.lat_deg, ORIGIN.lon_deg) == (0.0, 0.0)
    n, e = REF.project(ORIGIN.lat_deg + 1.0, ORIGIN.lon_deg)
    assert n == pytest.approx(EARTH_RADIUS_M * math.pi / 180.0, rel=1e-12)   # 111194.93 m
    assert e == pytest.approx(0.0, abs=1e-6)


def test_north_along_the_meridian_is_exact():
    lat, lon, alt = REF.global_from_ned((1000.0, 0.0, -12.5))
    assert lat == pytest.approx(ORIGIN.lat_deg + math.degrees(1000.0 / EARTH_RADIUS_M), abs=1e-12)
    assert lon == pytest.approx(ORIGIN.lon_deg, abs=1e-12)
    assert alt == pytest.approx(500.5)                  # z down: 12.5 m above the origin
    # 1 degree of latitude on PX4's sphere: 2 pi R / 360 = 111 194.93 m
    n, e, d = REF.ned_from_global(ORIGIN.lat_deg + 1.0, ORIGIN.lon_deg, ORIGIN.alt_m)
    assert n == pytest.approx(111194.93, abs=0.01) and e == pytest.approx(0.0, abs=1e-6) and d == 0.0


@pytest.mark.parametrize("lat, lon", [(47.4, 8.55), (47.39, 8.50), (47.5, 8.7), (46.0, 7.0),
                                      (47.397742, 9.545594), (40.0, 0.0)])
def test_distance_and_bearing_are_the_great_circle_ones(lat, lon):
    # the azimuthal equidistant projection keeps the distance and the bearing from its centre
    n, e = REF.project(lat, lon)
    assert math.hypot(n, e) == pytest.approx(_haversine_m(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon),
                                             rel=1e-9, abs=1e-6)
    assert math.atan2(e, n) == pytest.approx(_bearing_rad(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon), abs=1e-9)


@pytest.mark.parametrize("ned", [(0.0, 100.0, 0.0), (-250.0, 730.0, 3.0), (5000.0, -5000.0, 0.0),
                                 (0.01, -0.02, 0.0)])
def test_distance_and_bearing_from_the_origin_are_kept(ned):
    """The other direction: a local position's great-circle distance and bearing from the
    origin are its local ones, and it comes back through ned_from_global."""
    lat, lon, _ = REF.global_from_ned(ned)
    dist = math.hypot(ned[0], ned[1])
    assert _haversine_m(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon) == pytest.approx(dist, abs=1e-6)
    assert _bearing_rad(ORIGIN.lat_deg, ORIGIN.lon_deg, lat, lon) == pytest.approx(
        math.atan2(ned[1], ned[0]), abs=1e-9 / min(1.0, dist))   # float resolution of degrees
    back = REF.ned_from_global(lat, lon, ORIGIN.alt_m - ned[2])
    assert back == pytest.approx(ned, abs=1e-6)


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


def test_global_int_is_1e7_degrees():
    lat, lon, alt = REF.global_from_ned((12.0, -7.0, -30.0))
    li, lo, a = REF.global_int_from_ned((12.0, -7.0, -30.0))
    assert (li, lo) == (round(lat * 1e7), round(lon * 1e7)) and a == alt


def test_a_bad_origin_is_refused():
    with pytest.raises(ValueError, match="origin"):
        LocalGeo(GeoOrigin(91.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="origin"):
        LocalGeo(GeoOrigin(NAN, 0.0, 0.0))
