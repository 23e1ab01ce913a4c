"""The scale of JSBSim's own WGS84 state at the world origin, for the physics.

Everything a MAVLink client sees (GLOBAL_POSITION_INT, HOME_POSITION, mission items, DO_REPOSITION) goes
through PX4's ``map_projection`` instead, ``d3arc.geo.GeoFrame``, so a client that projects with PX4's
formulas lands on the same local metres the vehicle reports. ``JsbsimGrid`` is only the scale at which
physics positions are read from JSBSim, so that its integrated velocity and the world metres agree to
millimetres.
"""

from __future__ import annotations

import math

from d3arc.geo import WORLD_ORIGIN, GeoFrame


class JsbsimGrid:
    """Metres per radian of JSBSim's geodetic latitude/longitude at the world origin (WGS84)."""

    A = 6378137.0
    E2 = 6.69437999014e-3

    def __init__(self, lat0_deg: float = WORLD_ORIGIN[0], lon0_deg: float = WORLD_ORIGIN[1],
                 alt0_m: float = WORLD_ORIGIN[2]):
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


class AnchoredGeoFrame(GeoFrame):
    """PX4's ``map_projection`` about ``geodetic`` (lat deg, lon deg, AMSL m) placed at the world ENU point
    ``at`` instead of at the world origin: a standalone flight-sim puts vehicle 0's spawn at PX4 SITL's
    default home, where PX4's own SITL starts and where QGroundControl and MAVSDK examples expect it."""

    def __init__(self, at: tuple[float, float, float], geodetic: tuple[float, float, float] = WORLD_ORIGIN):
        super().__init__(geodetic[0], geodetic[1], geodetic[2] - at[2])
        self.at = (float(at[0]), float(at[1]))

    def to_geodetic(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        return super().to_geodetic(x - self.at[0], y - self.at[1], z)

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        e, n, u = super().to_local(lat_deg, lon_deg, alt_m)
        return e + self.at[0], n + self.at[1], u
