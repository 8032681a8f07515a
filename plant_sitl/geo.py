"""Local NED/ENU <-> global (WGS-84 latitude, longitude, altitude AMSL) about an origin, as PX4 does.

The SITL's one conversion between its local frame and global coordinates: the
GLOBAL_POSITION_INT, GPS_RAW_INT, GPS_GLOBAL_ORIGIN and POSITION_TARGET_GLOBAL_INT streams,
missions and the geofence, DO_REPOSITION, DO_SET_HOME, DO_ORBIT and
SET_POSITION_TARGET_GLOBAL_INT all go through one :class:`LocalGeo` (the autopilot's ``proj``).

PX4 (``src/lib/geo/geo.cpp``, ``MapProjection::project`` / ``reproject``) projects with the
azimuthal equidistant projection about the reference point of its local frame, on a sphere of
radius ``CONSTANTS_RADIUS_OF_EARTH`` = 6 371 000 m: the distance and the bearing from the origin
are the great-circle distance and initial bearing, so a point 100 m north of the origin is
100 / R rad of latitude north of it. x is north, y east, in metres; altitude: local NED z is
down, ``alt_amsl_m = origin_alt_m - z`` (ENU up = alt_amsl_m - origin_alt_m).

Angles in degrees at the interface (``lat_deg``, ``lon_deg``), metres for distances.
"""

from __future__ import annotations

import math
from typing import NamedTuple

EARTH_RADIUS_M = 6371000.0          # PX4's CONSTANTS_RADIUS_OF_EARTH


class GeoOrigin(NamedTuple):
    """The reference point of the local frame (PX4's GPS_GLOBAL_ORIGIN)."""
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0              # AMSL


class LocalGeo:
    """Conversions about one origin (the trigonometry of the origin done once)."""

    __slots__ = ("origin", "_lat", "_lon", "_sin_lat", "_cos_lat")

    def __init__(self, origin: GeoOrigin):
        if not (math.isfinite(origin.lat_deg) and -90.0 <= origin.lat_deg <= 90.0
                and math.isfinite(origin.lon_deg) and -180.0 <= origin.lon_deg <= 180.0
                and math.isfinite(origin.alt_m)):
            raise ValueError(f"origin {tuple(origin)} is not a latitude/longitude/altitude")
        self.origin = GeoOrigin(float(origin.lat_deg), float(origin.lon_deg), float(origin.alt_m))
        self._lat = math.radians(origin.lat_deg)
        self._lon = math.radians(origin.lon_deg)
        self._sin_lat = math.sin(self._lat)
        self._cos_lat = math.cos(self._lat)

    # -------------------------------------------------------- PX4's project / reproject
    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north_m, east_m) of a latitude/longitude (PX4's MapProjection::project)."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(lon - self._lon)
        arg = max(-1.0, min(1.0, self._sin_lat * sin_lat + self._cos_lat * cos_lat * cos_dlon))
        c = math.acos(arg)
        k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
        north = k * (self._cos_lat * sin_lat - self._sin_lat * cos_lat * cos_dlon) * EARTH_RADIUS_M
        east = k * cos_lat * math.sin(lon - self._lon) * EARTH_RADIUS_M
        return north, east

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a local north/east position (PX4's MapProjection::reproject)."""
        x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c == 0.0:
            return self.origin.lat_deg, self.origin.lon_deg
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(max(-1.0, min(1.0, cos_c * self._sin_lat + x * sin_c * self._cos_lat / c)))
        lon = self._lon + math.atan2(y * sin_c, c * self._cos_lat * cos_c - x * self._sin_lat * sin_c)
        return math.degrees(lat), _wrap180(math.degrees(lon))

    # ------------------------------------------------------------------ NED and ENU
    def global_from_ned(self, pos_ned_m) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED position."""
        lat, lon = self.reproject(pos_ned_m[0], pos_ned_m[1])
        return lat, lon, self.origin.alt_m - pos_ned_m[2]

    def ned_from_global(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """The local NED position of a global one."""
        n, e = self.project(lat_deg, lon_deg)
        return n, e, self.origin.alt_m - alt_amsl_m

    def global_from_enu(self, pos_enu_m) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local ENU position."""
        lat, lon = self.reproject(pos_enu_m[1], pos_enu_m[0])
        return lat, lon, self.origin.alt_m + pos_enu_m[2]

    def enu_from_global(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """The local ENU position of a global one."""
        n, e = self.project(lat_deg, lon_deg)
        return e, n, alt_amsl_m - self.origin.alt_m

    def global_int_from_ned(self, pos_ned_m) -> tuple[int, int, float]:
        """(lat 1e-7 deg, lon 1e-7 deg, alt_amsl_m) as MAVLink's *_INT messages carry them."""
        lat, lon, alt = self.global_from_ned(pos_ned_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), alt


def _wrap180(lon_deg: float) -> float:
    return (lon_deg + 180.0) % 360.0 - 180.0
