"""Local <-> global coordinates, as PX4's ``lib/geo`` map projection does it.

PX4 projects latitude/longitude onto a plane tangent at a reference point with the azimuthal
equidistant projection (``MapProjection::project`` / ``reproject``, Earth radius
CONSTANTS_RADIUS_OF_EARTH = 6 371 000 m): the distance from the reference and the bearing to a
point are the great-circle distance and initial bearing. x is north, y east, in metres; the
altitude is AMSL minus the reference altitude (up), so local NED z = ref_alt - alt.

This is the SITL's one conversion between the local frame and the global one: telemetry
(GLOBAL_POSITION_INT), missions, DO_REPOSITION, DO_SET_HOME, DO_ORBIT and
SET_POSITION_TARGET_GLOBAL_INT all go through it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

EARTH_RADIUS_M = 6371000.0          # PX4 CONSTANTS_RADIUS_OF_EARTH


class MapProjection(NamedTuple):
    """The reference point (degrees, metres AMSL) of a local frame."""
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north_m, east_m) of a latitude/longitude."""
        return project(self, lat_deg, lon_deg)

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a local north/east position."""
        return reproject(self, north_m, east_m)

    def ned_from_global(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        n, e = project(self, lat_deg, lon_deg)
        return (n, e, self.alt_m - alt_m)

    def global_from_ned(self, ned) -> tuple[float, float, float]:
        lat, lon = reproject(self, ned[0], ned[1])
        return (lat, lon, self.alt_m - ned[2])

    def enu_from_global(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        n, e = project(self, lat_deg, lon_deg)
        return (e, n, alt_m - self.alt_m)

    def global_from_enu(self, enu) -> tuple[float, float, float]:
        lat, lon = reproject(self, enu[1], enu[0])
        return (lat, lon, self.alt_m + enu[2])


def project(ref: MapProjection, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    rlat, rlon = math.radians(ref.lat_deg), math.radians(ref.lon_deg)
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    rs, rc = math.sin(rlat), math.cos(rlat)
    cos_d_lon = math.cos(lon - rlon)
    arg = max(-1.0, min(1.0, rs * sin_lat + rc * cos_lat * cos_d_lon))
    c = math.acos(arg)
    k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
    north = k * (rc * sin_lat - rs * cos_lat * cos_d_lon) * EARTH_RADIUS_M
    east = k * cos_lat * math.sin(lon - rlon) * EARTH_RADIUS_M
    return north, east


def reproject(ref: MapProjection, north_m: float, east_m: float) -> tuple[float, float]:
    rlat, rlon = math.radians(ref.lat_deg), math.radians(ref.lon_deg)
    rs, rc = math.sin(rlat), math.cos(rlat)
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return ref.lat_deg, ref.lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(max(-1.0, min(1.0, cos_c * rs + x * sin_c * rc / c)))
    lon = rlon + math.atan2(y * sin_c, c * rc * cos_c - x * rs * sin_c)
    return math.degrees(lat), (math.degrees(lon) + 180.0) % 360.0 - 180.0


def distance_bearing(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> tuple[float, float]:
    """Great-circle distance (m, haversine) and initial bearing (rad from north, clockwise)."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dl = math.radians(lon2_deg - lon1_deg)
    a = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    d = 2.0 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))
    b = math.atan2(math.sin(dl) * math.cos(p2),
                   math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))
    return d, b
