"""What an autopilot link hands to the agent: stamped telemetry and obstacle ranges, in fixed units.

Units everywhere in this package: metres, metres per second, degrees at the interface (radians only
inside MAVLink messages), NED local frame with its origin at the vehicle's home, yaw as NED heading
(0 = north, clockwise positive), gimbal tilt as degrees below the horizon (0 horizon .. 90 down),
time as the autopilot's ``time_boot_ms`` (milliseconds since the autopilot booted; in simulation
that is the simulation clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple


class AutopilotError(RuntimeError):
    """A step of the autopilot protocol failed; the message says which step and why."""


class AutopilotTimeout(AutopilotError):
    """The autopilot did not answer or reach a state in time."""


class NoGimbal(AutopilotError):
    """The vehicle has no gimbal (or none its autopilot drives): found before arming, the robot stays down."""


class VehicleDown(AutopilotError):
    """The vehicle disarmed in the air on its own (a crash, a flight termination): this robot is out."""


@dataclass(frozen=True)
class Telemetry:
    """One position sample with the newest attitude, gimbal and state known when it arrived."""

    time_boot_ms: int
    north_m: float
    east_m: float
    down_m: float
    v_north_m_s: float = 0.0
    v_east_m_s: float = 0.0
    v_down_m_s: float = 0.0
    yaw_deg: float = math.nan
    gimbal_tilt_deg: float = math.nan
    armed: bool = False
    custom_mode: int = 0
    landed_state: int = 0  # MAV_LANDED_STATE: 0 unknown, 1 on ground, 2 in air, 3 takeoff, 4 landing

    @property
    def altitude_m(self) -> float:
        """Height above home (positive up)."""
        return -self.down_m

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.north_m, self.east_m, self.down_m)

    def distance_to(self, north_m: float, east_m: float, down_m: float) -> float:
        return math.dist(self.position, (north_m, east_m, down_m))


class RangeReading(NamedTuple):
    """One range measurement of a fixed sensor, in the body frame of the vehicle.

    ``bearing_deg`` is the sensor's azimuth from the nose, clockwise (FRD); ``elevation_deg`` is its
    angle above the horizontal plane (+90 up, -90 down). ``half_fov_deg`` is half the horizontal width
    the reading stands for. ``distance_m`` is ``math.inf`` when the sensor sees nothing within its range.

    Immutable, like the other records here, but a named tuple: an agent makes one per bin of every
    OBSTACLE_DISTANCE it reads (72 per LiDAR instant, ten times a simulated second in flight), and a
    frozen dataclass took 2.6 us each to build (positional), the named tuple 0.4 us.
    """

    sensor_id: int
    bearing_deg: float
    elevation_deg: float
    half_fov_deg: float
    distance_m: float
    time_boot_ms: int = 0
    max_range_m: float = math.inf


@dataclass(frozen=True)
class ObstacleRanges:
    """The newest reading of every range sensor; ``time_boot_ms`` is the oldest stamp among them."""

    time_boot_ms: int
    readings: tuple[RangeReading, ...] = field(default_factory=tuple)

    def closest(self) -> RangeReading | None:
        return min(self.readings, key=lambda r: r.distance_m, default=None)
