"""LiDAR: ``count`` horizontal LiDARs around the body (the paper's six), each scanning its own sector.

Sensor i points at NED heading ``yaw + i * 360 / count`` (sensor 0 straight ahead, then clockwise seen
from above, as PX4's OBSTACLE_DISTANCE sectors), level with the horizon, and guards the sector of
360 / count degrees centred on it. Together they scan 360 degrees in ``SCAN_BINS`` bins 10 degrees
apart (OBSTACLE_DISTANCE sectors of 10 degrees); each bin reads the distance to the nearest tree
surface within its 10 degrees (exact: ``World.lidar_scans``) or the terrain along its centre, or
``max_range`` when nothing is within range, and each sensor reads the nearest of its sector's bins.
Six single beams would leave 55-degree gaps in which a crown stays unseen until the vehicle is in
it; even one ray per bin missed a conifer's tip at the sensor's height (a disc 0.2 m wide) until
the vehicle was in it. Ranges are exact geometry; no noise is added, so tests can check them against
known obstacles.

Beam layers (``elevations_deg``, the scenario's ``sensing.lidar_elevations_deg``: level and 15 degrees
down by default): a bin reads the nearest surface any layer reaches, as its horizontal distance (PX4
projects a 3-D sensor's points onto its obstacle map the same way). A level plane alone passes over
a tree top just below the vehicle: seed 1's mission lost a robot that flew into a tip 0.5 m below
and 1.9 m beside it. Straight down, the vehicle's downward distance sensor reads the terrain or the
tree top below it (``down_world``).
"""

from __future__ import annotations

import functools
import math

import numpy as np


SCAN_BINS = 36
SCAN_STEP_DEG = 360.0 / SCAN_BINS


_BIN_OFFSETS_DEG = np.arange(SCAN_BINS) * SCAN_STEP_DEG


def scan_headings_deg(yaw_deg: float) -> np.ndarray:
    """NED heading of each scan ray for a body yaw (ray 0 straight ahead, then clockwise), [0, 360)."""
    return np.mod(yaw_deg + _BIN_OFFSETS_DEG, 360.0)


def scan_directions(yaw_deg: float, elevation_deg: float = 0.0) -> np.ndarray:
    """Unit ENU direction of each scan ray for a body yaw, level or ``elevation_deg`` above the horizon
    (below, if negative), (SCAN_BINS, 3)."""
    return scan_beams(yaw_deg, (elevation_deg,))[1]


def scan_beams(yaw_deg: float, elevations_deg) -> tuple[np.ndarray, np.ndarray]:
    """(NED heading of each scan ray in radians, (layers * SCAN_BINS, 3) unit ENU directions, layer by
    layer): what the LiDAR casts for a body yaw, its trigonometry done once for every layer."""
    h = np.radians(scan_headings_deg(yaw_deg))
    sin_h, cos_h = np.sin(h), np.cos(h)
    dirs = np.empty((len(elevations_deg) * SCAN_BINS, 3))
    for k, e in enumerate(elevations_deg):
        c, s = math.cos(math.radians(e)), math.sin(math.radians(e))
        layer = dirs[k * SCAN_BINS:(k + 1) * SCAN_BINS]
        layer[:, 0] = c * sin_h
        layer[:, 1] = c * cos_h
        layer[:, 2] = s
    return h, dirs


@functools.lru_cache(maxsize=None)
def sensor_of_rays(count: int) -> np.ndarray:
    """Which of ``count`` sensors each scan ray belongs to: the one whose sector [c - w/2, c + w/2) holds it."""
    sector = 360.0 / count
    owners = np.floor((np.arange(SCAN_BINS) * SCAN_STEP_DEG + sector / 2.0) / sector).astype(int) % count
    owners.flags.writeable = False   # shared by every caller (cached per count)
    return owners


def sector_minima(scan, count: int) -> np.ndarray:
    """Each sensor's reading: the nearest of its sector's rays (``scan`` holds the SCAN_BINS rays)."""
    out = np.full(count, np.inf)
    np.minimum.at(out, sensor_of_rays(count), np.asarray(scan, float))
    return out


def scan_world(world, origins, yaws_deg, max_range: float, elevations_deg=(0.0,)):
    """The scans (SCAN_BINS ranges each) from ``origins`` (ENU) with body yaws ``yaws_deg``, each bin the
    nearest over the beam layers ``elevations_deg``: the world's ``lidar_scans`` in one query, or, for a
    stand-in world with rays only, one ray per bin and layer."""
    if hasattr(world, "lidar_scans"):
        return world.lidar_scans(origins, yaws_deg, max_range, elevations_deg)
    return [np.min([world.ray_distances(np.broadcast_to(np.asarray(o, float), (SCAN_BINS, 3)),
                                        scan_directions(yw, e), max_range) for e in elevations_deg], axis=0)
            for o, yw in zip(origins, yaws_deg)]


def down_world(world, origins, max_range: float):
    """Straight-down ranges from ``origins`` (ENU): the world's exact ``down_distances``, or, for a
    stand-in world with rays only, a ray each."""
    if hasattr(world, "down_distances"):
        return world.down_distances(origins, max_range)
    return world.ray_distances(origins, [(0.0, 0.0, -1.0)] * len(origins), max_range)


class Lidar:
    def __init__(self, world, count: int = 6, max_range: float = 40.0, rate_hz: float = 10.0,
                 elevations_deg=(0.0,)):
        if count < 1:
            raise ValueError(f"LiDAR count {count} is invalid: valid counts are 1..72")
        if not max_range > 0:
            raise ValueError(f"LiDAR max_range {max_range} m is invalid: it must be above 0 m")
        self.world = world
        self.count = int(count)
        self.max_range = float(max_range)
        self.rate_hz = float(rate_hz)
        self.elevations_deg = tuple(float(e) for e in elevations_deg)
        if not self.elevations_deg or any(not -60.0 <= e <= 60.0 for e in self.elevations_deg):
            raise ValueError(f"LiDAR layers {list(self.elevations_deg)} are invalid: 1 or more, each within "
                             "60 degrees of the horizon")

    @classmethod
    def from_config(cls, world, config) -> "Lidar":
        s = config.sensing
        return cls(world, s.lidar_count, s.lidar_range_m, s.lidar_rate_hz, s.lidar_elevations_deg)

    @property
    def period_s(self) -> float:
        """Time between two readings on the simulation clock."""
        return 1.0 / self.rate_hz

    def headings_deg(self, yaw_deg: float) -> np.ndarray:
        """NED heading of each sensor for a body yaw, degrees in [0, 360)."""
        return np.mod(yaw_deg + np.arange(self.count) * 360.0 / self.count, 360.0)

    def scan(self, position, yaw_deg: float) -> np.ndarray:
        """Range (m) of each of the SCAN_BINS bins from ``position`` (ENU world) with body yaw ``yaw_deg``."""
        return np.asarray(scan_world(self.world, [position], [yaw_deg], self.max_range, self.elevations_deg)[0])

    def ranges(self, position, yaw_deg: float) -> np.ndarray:
        """Range (m) read by each sensor: the nearest thing in its sector."""
        return sector_minima(self.scan(position, yaw_deg), self.count)

    def nearest(self, position, yaw_deg: float) -> tuple[float, float]:
        """(range, NED heading in degrees) of the closest reading."""
        r = self.ranges(position, yaw_deg)
        i = int(np.argmin(r))
        return float(r[i]), float(self.headings_deg(yaw_deg)[i])


def sector_width_deg(count: int) -> float:
    return 360.0 / count if count else math.nan
