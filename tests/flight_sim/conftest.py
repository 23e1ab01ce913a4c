import pytest


class FlatWorld:
    """Stand-in with the world's interface (flight_sim/README.md): flat terrain at a fixed height."""

    def __init__(self, height: float = 0.0, size=(530.0, 530.0, 165.0)):
        self.height = height
        self.size = size

    def terrain_height(self, x: float, y: float) -> float:
        return self.height

    def ray_distance(self, origin, direction, max_range: float) -> float:
        import math
        oz, dz = origin[2], direction[2]
        if dz < -1e-9:
            d = (oz - self.height) / -dz
            if d <= max_range:
                return d
        return math.inf


@pytest.fixture
def flat_world():
    return FlatWorld(0.0)
