"""Local NED <-> global (WGS-84 latitude, longitude, altitude AMSL) about an origin, as PX4 does.

The one place the SITL converts between its local frame and global coordinates: the
GLOBAL_POSITION_INT, GPS_RAW_INT, GPS_GLOBAL_ORIGIN and POSITION_TARGET_GLOBAL_INT streams
read it, and so may whatever turns a global setpoint or a mission item into a local one.

PX4 (``src/lib/geo/geo.cpp``, ``MapProjection``) projects with the azimuthal equidistant
projection about the reference point of its local frame, on a sphere of radius
``CONSTANTS_RADIUS_OF_EARTH`` = 6 371 000 m: the distance and the bearing from the origin
are exact, so a point 100 m north of the origin is 100 / R rad of latitude north of it.
Altitude: local z is down, ``alt_amsl_m = origin_alt_m - z``.

Angles in degrees at the interface (``lat_deg``, ``lon_deg``), metres for distances.
"""

from __future__ import annotations

import math
from typing import NamedTuple

EARTH_RADIUS_M = 6371000.0          # PX4's CONSTANTS_RADIUS_OF_EARTH


class GeoOrigin(NamedTuple):
    """The reference point of the local NED frame (PX4's GPS_GLOBAL_ORIGIN)."""
    lat_deg: float
    lon_deg: float
    alt_m: float                    # AMSL


class _Ref:
    __slots__ = ("lat", "lon", "sin_lat", "cos_lat", "alt_m")

    def __init__(self, origin: GeoOrigin):
        self.lat = math.radians(origin.lat_deg)
        self.lon = math.radians(origin.lon_deg)
        self.sin_lat = math.sin(self.lat)
        self.cos_lat = math.cos(self.lat)
        self.alt_m = float(origin.alt_m)


class LocalGeo:
    """Conversions about one origin (the trigonometry of the origin done once)."""

    def __init__(self, origin: GeoOrigin):
        if not (math.isfinite(origin.lat_deg) and -90.0 <= origin.lat_deg <= 90.0
                and math.isfinite(origin.lon_deg) and -180.0 <= origin.lon_deg <= 180.0
                and math.isfinite(origin.alt_m)):
            raise ValueError(f"origin {tuple(origin)} is not a latitude/longitude/altitude")
        self.origin = origin
        self._r = _Ref(origin)

    def global_from_ned(self, pos_ned_m) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED position."""
        r = self._r
        x = pos_ned_m[0] / EARTH_RADIUS_M
        y = pos_ned_m[1] / EARTH_RADIUS_M
        c = math.sqrt(x * x + y * y)
        if c > 0.0:
            sin_c, cos_c = math.sin(c), math.cos(c)
            lat = math.asin(cos_c * r.sin_lat + x * sin_c * r.cos_lat / c)
            lon = r.lon + math.atan2(y * sin_c, c * r.cos_lat * cos_c - x * r.sin_lat * sin_c)
        else:
            lat, lon = r.lat, r.lon
        return math.degrees(lat), _wrap180(math.degrees(lon)), r.alt_m - pos_ned_m[2]

    def ned_from_global(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """The local NED position of a global one."""
        r = self._r
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(lon - r.lon)
        arg = max(-1.0, min(1.0, r.sin_lat * sin_lat + r.cos_lat * cos_lat * cos_dlon))
        c = math.acos(arg)
        k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
        n = k * (r.cos_lat * sin_lat - r.sin_lat * cos_lat * cos_dlon) * EARTH_RADIUS_M
        e = k * cos_lat * math.sin(lon - r.lon) * EARTH_RADIUS_M
        return n, e, r.alt_m - alt_amsl_m

    def global_int_from_ned(self, pos_ned_m) -> tuple[int, int, float]:
        """(lat 1e-7 deg, lon 1e-7 deg, alt_amsl_m) as MAVLink's *_INT messages carry them."""
        lat, lon, alt = self.global_from_ned(pos_ned_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), alt


def _wrap180(lon_deg: float) -> float:
    return (lon_deg + 180.0) % 360.0 - 180.0
