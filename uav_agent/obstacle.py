"""The robot's 360-degree obstacle check (D3ARC online phase, "Obstacle Avoidance Mechanism").

The paper: when an obstacle is detected along the direction of motion closer than sd_min, the robot
halts movement in that direction. Read here as: every range reading closer than ``safety_distance_m``
forbids any motion with a component toward the part of space that reading covers, and the commanded
displacement is replaced by the nearest displacement that has no such component. Motion sideways
along an obstacle or away from it survives; motion toward it is cut to zero.

A reading stands for a sector (its bearing +- ``half_fov_deg``), and the obstacle may be anywhere in
it, so the sector's centre and both edges each forbid their half-plane: with 6 LiDARs that keeps a
move 60 degrees off a blocked sensor's axis from grazing the obstacle at its sector's edge. Readings
more than 45 degrees above or below the horizon guard the vertical axis only. A level reading closer
than sd_min also halts a descent (a reading of this project, not the paper's): a crown beside the robot
widens below it, and in flight-sim's forest robots descending beside one flew into it.

Pure and stateless: the agent calls it before it flies a command and again on each new set of
ranges while it flies (with the displacement still to go), so that an obstacle that comes within
sd_min during the move halts it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

from .autopilot.types import RangeReading

VERTICAL_ELEVATION_DEG = 45.0
_EPS = 1e-9


@dataclass(frozen=True)
class ObstacleCheck:
    """The outcome: the commanded and the allowed displacement (NED metres), and the close readings
    the commanded motion headed toward."""

    commanded: tuple[float, float, float]
    allowed: tuple[float, float, float]
    blocking: tuple[RangeReading, ...]

    @property
    def suppressed(self) -> bool:
        """True when any part of the commanded motion was removed."""
        return math.dist(self.commanded, self.allowed) > 1e-6

    @property
    def suppressed_m(self) -> float:
        """Length of the removed part of the motion."""
        return math.dist(self.commanded, self.allowed)


def _project_to_cone(u: tuple[float, float], normals: list[tuple[float, float]]) -> tuple[float, float]:
    """Nearest point to u in {v : v . w <= 0 for every w in normals} (a convex cone in the plane).

    In 2-D the nearest point is u itself, its projection onto one constraint's boundary line, or the
    origin; try them all and keep the nearest feasible one.
    """
    def feasible(v: tuple[float, float]) -> bool:
        return all(v[0] * w[0] + v[1] * w[1] <= _EPS for w in normals)

    if feasible(u):
        return u
    best, best_d = (0.0, 0.0), math.hypot(*u)
    for w in normals:
        dot = u[0] * w[0] + u[1] * w[1]
        if dot <= 0.0:
            continue
        v = (u[0] - dot * w[0], u[1] - dot * w[1])
        d = math.hypot(u[0] - v[0], u[1] - v[1])
        if d < best_d and feasible(v):
            best, best_d = v, d
    return best


def check_motion(displacement_ned: tuple[float, float, float], yaw_deg: float,
                 readings: Iterable[RangeReading], safety_distance_m: float,
                 vertical_safety_distance_m: float | None = None) -> ObstacleCheck:
    """Suppress the parts of ``displacement_ned`` (metres, NED) that head toward a close obstacle.

    ``yaw_deg`` is the vehicle's NED heading, which turns the readings' body bearings into NED
    azimuths. A reading blocks when its distance is below ``safety_distance_m`` (sd_min); a reading
    looking up or down, below ``vertical_safety_distance_m`` where given (a vehicle brakes from its
    vertical speed there, not from its horizontal one).
    """
    vertical_sd = safety_distance_m if vertical_safety_distance_m is None else vertical_safety_distance_m
    dn, de, dd = (float(v) for v in displacement_ned)
    commanded = (dn, de, dd)
    blocking: list[RangeReading] = []
    normals: list[tuple[float, float]] = []
    readings_close: list[RangeReading] = []   # the level ones closer than sd_min
    for r in readings:
        vertical = abs(r.elevation_deg) > VERTICAL_ELEVATION_DEG
        if not r.distance_m < (vertical_sd if vertical else safety_distance_m):
            continue
        if vertical:
            # Looking down it forbids descending, looking up climbing.
            if (r.elevation_deg < 0.0 and dd > 0.0) or (r.elevation_deg > 0.0 and dd < 0.0):
                dd = 0.0
                blocking.append(r)
            continue
        readings_close.append(r)
        azimuth = yaw_deg + r.bearing_deg
        half = min(max(r.half_fov_deg, 0.0), 89.0)
        mine = [(math.cos(math.radians(a)), math.sin(math.radians(a)))
                for a in (azimuth - half, azimuth, azimuth + half)]
        normals.extend(mine)
        if any(dn * w[0] + de * w[1] > _EPS for w in mine):
            blocking.append(r)
    if dd > 0.0 and readings_close:
        # Descending beside a close obstacle: in a forest what is beside the robot widens below it
        # (a crown), so going down closes in on it though the reading looks level.
        dd = 0.0
        blocking.extend(r for r in readings_close if r not in blocking)
    an, ae = _project_to_cone((dn, de), normals) if normals else (dn, de)
    return ObstacleCheck(commanded=commanded, allowed=(an, ae, dd), blocking=tuple(blocking))
