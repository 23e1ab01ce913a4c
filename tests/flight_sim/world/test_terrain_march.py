"""The compiled terrain ray marcher (flight_sim.world.kernels.cast, behind Terrain.raycast) against
dense samples of the exact bilinear surface: same hits and misses, and the hit where the ground is."""

import numpy as np
import pytest

from flight_sim.world.terrain import Terrain, mountain_heights
from flight_sim.world.world import RAY_STEPS


@pytest.fixture(scope="module")
def terrain():
    return Terrain(mountain_heights(4, 257, 1.0, 4.0, 108.0), 1.0, (-20.0, -20.0))


def _dense_first_hit(terrain, o, d, length, step=0.002):
    s = np.arange(0.0, length + step, step)
    p = o + s[:, None] * d
    clearance = p[:, 2] - terrain.height(p[:, 0], p[:, 1])
    below = np.nonzero(clearance <= 0)[0]
    return (s[below[0]] if below.size else np.inf), float(clearance.min())


@pytest.mark.parametrize("steps", [RAY_STEPS, {}], ids=["lidar", "camera"])
def test_rays_hit_where_dense_samples_find_the_ground(terrain, steps):
    rng = np.random.default_rng(11)
    n = 300
    o = np.stack([rng.uniform(0, 210, n), rng.uniform(0, 210, n), np.zeros(n)], axis=1)
    o[:, 2] = terrain.height(o[:, 0], o[:, 1]) + rng.uniform(0.3, 25.0, n)
    heading, elevation = rng.uniform(0, 2 * np.pi, n), rng.uniform(-np.pi / 2, 0.2, n)
    d = np.stack([np.cos(elevation) * np.sin(heading), np.cos(elevation) * np.cos(heading), np.sin(elevation)], 1)
    length = 40.0
    got = terrain.raycast(o, d, length, **steps)
    hits = 0
    for i in range(n):
        truth, closest = _dense_first_hit(terrain, o[i], d[i], length)
        if abs(closest) < 0.05 or (np.isfinite(truth) and truth > length - 0.5):
            continue   # grazing the ground, or hitting it at the end of the range: either answer is right
        assert np.isfinite(got[i]) == np.isfinite(truth), (i, got[i], truth)
        if np.isfinite(truth):
            hits += 1
            # Never past the ground, and where it stops the ground is at most 2 cm + 0.05 % of the
            # distance below the ray (a shallow ray may stop that close some way before it crosses).
            p = o[i] + got[i] * d[i]
            clearance = p[2] - terrain.height(p[0], p[1])
            assert got[i] <= truth + 0.01, (i, got[i], truth)
            assert -0.01 <= clearance <= 0.02 + 0.0005 * got[i] + 0.005, (i, got[i], truth, clearance)
    assert hits > 100


def test_rays_that_start_beyond_their_range_or_point_up_miss(terrain):
    o = np.array([[100.0, 100.0, float(terrain.height(100.0, 100.0)) + 5.0]] * 2)
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    got = terrain.raycast(o, d, np.array([40.0, 2.0]), **RAY_STEPS)
    assert np.isinf(got).all()
    assert terrain.raycast(o[1:], d[1:], 40.0, **RAY_STEPS)[0] == pytest.approx(5.0, abs=0.05)
