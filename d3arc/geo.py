"""World ENU metres <-> geodetic: PX4's ``map_projection``, once for the whole stack.

Azimuthal equidistant on a 6371 km sphere, both directions as PX4 writes them. The simulator reports
every MAVLink position through it and the agent places its vehicle's home with it, so both land on the
same local metres as a PX4-convention autopilot. ENU: x east, y north, z up from the origin's altitude.
The origin is the scenario's (``world.origin_lat_deg``, ``origin_lon_deg``, ``origin_alt_m``, read with
:func:`world_origin`); ``WORLD_ORIGIN`` is its default, PX4 SITL's default home.
"""

from __future__ import annotations

import math

WORLD_ORIGIN = (47.397742, 8.545594, 488.0)   # lat deg, lon deg, alt AMSL m (PX4 SITL's default home)
EARTH_RADIUS_M = 6371000.0                    # PX4 CONSTANTS_RADIUS_OF_EARTH


def world_origin(world) -> tuple[float, float, float]:
    """The scenario's world origin (lat deg, lon deg, alt AMSL m) from its ``world`` section (WorldConfig)."""
    return (float(world.origin_lat_deg), float(world.origin_lon_deg), float(world.origin_alt_m))


class GeoFrame:
    """Local ENU metres (x east, y north, z up) <-> lat/lon/AMSL about one origin."""

    def __init__(self, lat0_deg: float = WORLD_ORIGIN[0], lon0_deg: float = WORLD_ORIGIN[1],
                 alt0_m: float = WORLD_ORIGIN[2]):
        self.lat0_deg, self.lon0_deg, self.alt0_m = lat0_deg, lon0_deg, alt0_m
        self._lat0 = math.radians(lat0_deg)
        self._lon0 = math.radians(lon0_deg)
        self._sin_lat0 = math.sin(self._lat0)
        self._cos_lat0 = math.cos(self._lat0)

    def to_geodetic(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """ENU metres -> (lat deg, lon deg, alt AMSL m); PX4 map_projection_reproject."""
        xr, yr = y / EARTH_RADIUS_M, x / EARTH_RADIUS_M  # PX4 works in north (x), east (y)
        c = math.hypot(xr, yr)
        if c > 1e-12:
            sin_c, cos_c = math.sin(c), math.cos(c)
            lat = math.asin(cos_c * self._sin_lat0 + xr * sin_c * self._cos_lat0 / c)
            lon = self._lon0 + math.atan2(yr * sin_c, c * self._cos_lat0 * cos_c - xr * self._sin_lat0 * sin_c)
        else:
            lat, lon = self._lat0, self._lon0
        return math.degrees(lat), math.degrees(lon), self.alt0_m + z

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) -> ENU metres; PX4 map_projection_project."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_d_lon = math.cos(lon - self._lon0)
        arg = max(-1.0, min(1.0, self._sin_lat0 * sin_lat + self._cos_lat0 * cos_lat * cos_d_lon))
        c = math.acos(arg)
        k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
        north = k * (self._cos_lat0 * sin_lat - self._sin_lat0 * cos_lat * cos_d_lon) * EARTH_RADIUS_M
        east = k * cos_lat * math.sin(lon - self._lon0) * EARTH_RADIUS_M
        return east, north, alt_m - self.alt0_m
