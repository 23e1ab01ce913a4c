"""Where the agent is in the world: the vehicle's local NED frame placed in the world's ENU frame.

The autopilot reports positions in NED metres from its home and its home in lat/lon/AMSL; the RC and
the messages speak world ENU metres (flight_sim/README.md: origin at PX4 SITL's default home, a local
tangent plane). The projection is PX4's ``map_projection`` (azimuthal equidistant on a 6371 km sphere)
because that is what a PX4-convention autopilot uses between its local and global frames, so the
agent lands on the same metres as the vehicle. A real deployment passes its own world origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WORLD_ORIGIN = (47.397742, 8.545594, 488.0)   # lat deg, lon deg, alt AMSL m (PX4 SITL's default home)
EARTH_RADIUS_M = 6371000.0


def project_enu(lat_deg: float, lon_deg: float, alt_m: float,
                origin: tuple[float, float, float] = WORLD_ORIGIN) -> tuple[float, float, float]:
    """(lat, lon, AMSL) -> ENU metres from ``origin`` (PX4 map_projection_project)."""
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    lat, d_lon = math.radians(lat_deg), math.radians(lon_deg) - lon0
    cos_c = max(-1.0, min(1.0, math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(d_lon)))
    c = math.acos(cos_c)
    k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(d_lon)) * EARTH_RADIUS_M
    east = k * math.cos(lat) * math.sin(d_lon) * EARTH_RADIUS_M
    return east, north, alt_m - origin[2]


@dataclass(frozen=True)
class LocalFrame:
    """The vehicle's NED frame: its origin (home) in world ENU metres."""

    home_enu: tuple[float, float, float]

    @classmethod
    def from_home(cls, home_geodetic: tuple[float, float, float],
                  origin: tuple[float, float, float] = WORLD_ORIGIN) -> "LocalFrame":
        return cls(project_enu(*home_geodetic, origin=origin))

    def to_world(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        hx, hy, hz = self.home_enu
        return hx + east_m, hy + north_m, hz - down_m

    def to_local(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """World ENU -> local (north, east, down)."""
        hx, hy, hz = self.home_enu
        return y_m - hy, x_m - hx, hz - z_m


def enu_offset_to_ned(dx_m: float, dy_m: float, dz_m: float) -> tuple[float, float, float]:
    """An ENU displacement (east, north, up) as NED (north, east, down)."""
    return dy_m, dx_m, -dz_m
