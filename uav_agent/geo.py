"""Where the agent is in the world: the vehicle's local NED frame placed in the world's ENU frame.

The autopilot reports positions in NED metres from its home and its home in lat/lon/AMSL; the RC and
the messages speak world ENU metres (flight_sim/README.md: origin at PX4 SITL's default home, a local
tangent plane). Home goes into the world through ``d3arc.geo`` (PX4's ``map_projection``) because that
is what a PX4-convention autopilot uses between its local and global frames, so the agent lands on the
same metres as the vehicle. The world origin is the scenario's (``world.origin_*``, ``d3arc.geo.world_origin``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from d3arc.geo import WORLD_ORIGIN, GeoFrame


@dataclass(frozen=True)
class LocalFrame:
    """The vehicle's NED frame: its origin (home) in world ENU metres."""

    home_enu: tuple[float, float, float]

    @classmethod
    def from_home(cls, home_geodetic: tuple[float, float, float],
                  origin: tuple[float, float, float] = WORLD_ORIGIN) -> "LocalFrame":
        return cls(GeoFrame(*origin).to_local(*home_geodetic))

    def to_world(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        hx, hy, hz = self.home_enu
        return hx + east_m, hy + north_m, hz - down_m

    def to_local(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """World ENU -> local (north, east, down)."""
        hx, hy, hz = self.home_enu
        return y_m - hy, x_m - hx, hz - z_m



# How far outside the world box a vehicle's home may be: a home farther off means the scenario's
# origin is not where the vehicle is (ArduPilot SITL's default home is 16 000 km from PX4's).
HOME_MARGIN_M = 5000.0


class HomeOutsideWorld(ValueError):
    """The vehicle's home is nowhere near the scenario's world: its origin (``world.origin_*``) is wrong."""


def check_home_in_world(frame: LocalFrame, home_geodetic: tuple[float, float, float],
                        size_m: tuple[float, float], origin: tuple[float, float, float]) -> None:
    """Raise :class:`HomeOutsideWorld` when ``frame``'s home is over ``HOME_MARGIN_M`` outside the world box."""
    x, y, _ = frame.home_enu
    off = math.hypot(max(0.0, -x, x - size_m[0]), max(0.0, -y, y - size_m[1]))
    if off > HOME_MARGIN_M:
        raise HomeOutsideWorld(
            f"the vehicle's home {home_geodetic[0]:.6f}, {home_geodetic[1]:.6f} is {off / 1000:.0f} km outside the "
            f"world, whose origin is {origin[0]:.6f}, {origin[1]:.6f}, {origin[2]:.1f} m: set world.origin_lat_deg, "
            "world.origin_lon_deg and world.origin_alt_m to where the world is")
