"""World ENU <-> geodetic, as the README's conventions fix them.

Two projections live here on purpose:
- ``GeoFrame`` is PX4's ``map_projection`` (azimuthal equidistant on a 6371 km sphere). Everything a
  MAVLink client sees (GLOBAL_POSITION_INT, HOME_POSITION, mission items, DO_REPOSITION) goes through it,
  so a client that projects with PX4's formulas lands on the same local metres the vehicle reports.
- ``JsbsimGrid`` is the scale of JSBSim's own WGS84 state at the world origin. Physics positions are
  read through it so that JSBSim's integrated velocity and the world metres agree to millimetres.
"""

from __future__ import annotations

import math

ORIGIN_LAT_DEG = 47.397742
ORIGIN_LON_DEG = 8.545594
ORIGIN_ALT_AMSL_M = 488.0
EARTH_RADIUS_M = 6371000.0  # PX4 CONSTANTS_RADIUS_OF_EARTH


class GeoFrame:
    """Local ENU metres (x east, y north, z up from the world floor) <-> lat/lon/AMSL."""

    def __init__(self, lat0_deg: float = ORIGIN_LAT_DEG, lon0_deg: float = ORIGIN_LON_DEG,
                 alt0_m: float = ORIGIN_ALT_AMSL_M):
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


class JsbsimGrid:
    """Metres per radian of JSBSim's geodetic latitude/longitude at the world origin (WGS84)."""

    A = 6378137.0
    E2 = 6.69437999014e-3

    def __init__(self, lat0_deg: float = ORIGIN_LAT_DEG, lon0_deg: float = ORIGIN_LON_DEG,
                 alt0_m: float = ORIGIN_ALT_AMSL_M):
        self.lat0 = math.radians(lat0_deg)
        self.lon0 = math.radians(lon0_deg)
        self.alt0_m = alt0_m
        s = math.sin(self.lat0)
        w = math.sqrt(1.0 - self.E2 * s * s)
        n_radius = self.A / w
        m_radius = self.A * (1.0 - self.E2) / (w * w * w)
        self.m_per_rad_lat = m_radius + alt0_m
        self.m_per_rad_lon = (n_radius + alt0_m) * math.cos(self.lat0)

    def to_local(self, lat_rad: float, lon_rad: float, alt_m: float) -> tuple[float, float, float]:
        return ((lon_rad - self.lon0) * self.m_per_rad_lon, (lat_rad - self.lat0) * self.m_per_rad_lat,
                alt_m - self.alt0_m)

    def to_geodetic_rad(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        return self.lat0 + y / self.m_per_rad_lat, self.lon0 + x / self.m_per_rad_lon, self.alt0_m + z
