import math
from dataclasses import dataclass

import numpy as np
import pytest


@dataclass(frozen=True)
class Box:
    lo: tuple
    hi: tuple


class FlatWorld:
    """Stand-in with the world's interface (flight_sim/README.md): flat terrain, optionally a step up
    (a cliff) east of ``cliff_x``, no trees; the base station near the box's south-west corner."""

    def __init__(self, height: float = 0.0, size=(530.0, 530.0, 165.0), base=(40.0, 40.0),
                 cliff_x: float = math.inf, cliff_height: float = 0.0):
        self.height = height
        self.bounds = Box((0.0, 0.0, 0.0), tuple(size))
        self.base_station = np.array([base[0], base[1], height])
        self.cliff_x, self.cliff_height = cliff_x, cliff_height

    def terrain_height(self, x: float, y: float) -> float:
        return self.height + (self.cliff_height if x >= self.cliff_x else 0.0)

    def body_contact(self, x: float, y: float, z: float, radius: float, below: float) -> str:
        """``World.body_contact``: no trees here, so only terrain rising above ``z`` under the disc's rim."""
        rim = [self.terrain_height(x + radius * math.cos(a), y + radius * math.sin(a))
               for a in np.arange(8) * (math.pi / 4.0)]
        return "terrain" if max(rim) > z else ""

    def spawn_points(self, n: int):
        return [(self.base_station[0] + 4.0 * i, self.base_station[1], self.height) for i in range(n)]

    def ray_distance(self, origin, direction, max_range: float) -> float:
        ox, oy, oz = origin
        dx, dy, dz = direction
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        dx, dy, dz = dx / norm, dy / norm, dz / norm
        best = max_range
        if dz < -1e-9:
            best = min(best, (oz - self.height) / -dz)
        if dx > 1e-9 and ox < self.cliff_x and oz < self.height + self.cliff_height:
            best = min(best, (self.cliff_x - ox) / dx)
        return best

    def ray_distances(self, origins, directions, max_range):
        return np.array([self.ray_distance(o, d, max_range) for o, d in zip(origins, directions)])


@pytest.fixture
def flat_world():
    return FlatWorld(0.0)
