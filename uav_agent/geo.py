"""Where the agent is in the world: the vehicle's local NED frame placed in the world's ENU frame.

The autopilot reports positions in NED metres from its home and its home in lat/lon/AMSL; the RC and
the messages speak world ENU metres (flight_sim/README.md: origin at PX4 SITL's default home, a local
tangent plane). Home goes into the world through ``d3arc.geo`` (PX4's ``map_projection``) because that
is what a PX4-convention autopilot uses between its local and global frames, so the agent lands on the
same metres as the vehicle. A real deployment passes its own world origin.
"""

from __future__ import annotations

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

