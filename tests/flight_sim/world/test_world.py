"""The world's ground truth: sites as the paper sets them, geometry queries against known shapes."""

import numpy as np
import pytest

from d3arc.config import Config, load
from flight_sim.world import CameraPose, Tree, World


@pytest.fixture(scope="module")
def world():
    return World.from_config(Config())


def test_sites_span_the_papers_distances(world):
    assert world.fire_sites.shape == (14, 3) and world.base_station_sites.shape == (2, 3)
    d = world.site_distances()
    assert d.min() == pytest.approx(18.0, abs=0.01) and d.max() == pytest.approx(275.0, abs=0.01)
    assert (d >= 18.0 - 0.01).all() and (d <= 275.0 + 0.01).all()
    lo, hi = world.bounds.lo, world.bounds.hi
    for s in np.vstack([world.fire_sites, world.base_station_sites]):
        assert lo[0] <= s[0] <= hi[0] and lo[1] <= s[1] <= hi[1]
        assert s[2] == pytest.approx(world.terrain_height(s[0], s[1]))


def test_some_sites_are_hidden_behind_terrain(world):
    hidden = 0
    for i, s in enumerate(world.fire_sites):
        eye = world.base_station_sites[i % 2] + [0, 0, 20.0]
        hidden += not world.line_of_sight(eye, s + [0, 0, 11.5], trees=False)
    assert 2 <= hidden <= 10


def test_terrain_is_mountainous_and_inside_the_box(world):
    x, y = np.meshgrid(np.linspace(0, 530, 60), np.linspace(0, 530, 60))
    h = world.terrain_height(x, y)
    assert h.shape == x.shape and isinstance(world.terrain_height(10.0, 20.0), float)
    assert np.ptp(h) > 60 and h.max() < world.bounds.hi[2] - 46


def test_same_seed_same_world_and_seed_changes_it():
    a, b = World.from_config(Config()), World.from_config(Config())
    assert np.array_equal(a.fire_sites, b.fire_sites) and np.array_equal(a.forest.x, b.forest.x)
    c = World.from_config(load(overrides=["world.seed=8"]))
    assert not np.array_equal(a.terrain.heights, c.terrain.heights)


def test_mission_picks_fire_and_base_station(world):
    w = World.from_config(load(overrides=["mission.fire_site=3", "mission.base_station_site=1"]))
    assert w.fire.site == 3 and np.allclose(w.fire.position, w.fire_sites[3])
    assert np.allclose(w.base_station, w.base_station_sites[1])
    assert w.fire.height == 46
    assert World.from_config(load(overrides=["mission.fire_enabled=false"])).fire is None


def test_spawn_points_near_the_base_station_and_apart(world):
    pts = world.spawn_points(6)
    assert len(pts) == 6
    for i, (x, y, z) in enumerate(pts):
        assert np.hypot(x - world.base_station[0], y - world.base_station[1]) < 30
        assert z == pytest.approx(world.terrain_height(x, y))
        for x2, y2, _ in pts[i + 1:]:
            assert np.hypot(x - x2, y - y2) >= 4.0 - 1e-9


def test_ray_distance_to_ground_and_tree():
    w = World.flat(size=(60, 60, 40), ground=2.0,
                   trees=[Tree(30, 35, 0, height=16, crown_base=4, crown_radius=3, trunk_radius=0.25)])
    assert w.ray_distance((10, 10, 12), (0, 0, -5), 100) == pytest.approx(10.0, abs=0.05)
    assert w.ray_distance((30, 30, 4), (0, 1, 0), 40) == pytest.approx(4.75, abs=1e-6)   # trunk
    # The crown at 8 m above its ground has radius 3 * (16 - 8) / 12 = 2.
    assert w.ray_distance((30, 30, 10), (0, 1, 0), 40) == pytest.approx(3.0, abs=1e-6)
    assert w.ray_distance((30, 30, 30), (0, 1, 0), 25) == 25.0
    assert not w.line_of_sight((30, 20, 5), (30, 50, 5))
    assert w.line_of_sight((20, 20, 5), (20, 50, 5))
    assert w.line_of_sight((30, 20, 5), (30, 50, 5), trees=False)


def test_ridge_blocks_line_of_sight():
    h = np.zeros((101, 101), np.float32)
    h[:, 48:53] = 30.0
    w = World.flat(size=(100, 100, 60), heights=h)
    assert not w.line_of_sight((20, 50, 10), (80, 50, 10))
    assert w.line_of_sight((20, 50, 40), (80, 50, 40))
    assert w.ray_distance((20, 50, 10), (1, 0, 0), 100) == pytest.approx(47 + 10 / 30 - 20, abs=0.05)


def test_fire_visibility_ground_truth():
    h = np.zeros((201, 201), np.float32)
    h[:, 120:125] = 60.0
    w = World.flat(size=(200, 200, 120), heights=h, fire_at=(160, 100))
    seen = w.fire_visibility(CameraPose(160, 40, 30, yaw_deg=0, tilt_deg=10), 320, 180, 90)
    assert seen.in_view and not seen.occluded and seen.visible_fraction > 0.9 and seen.pixel_share > 0.005
    hidden = w.fire_visibility(CameraPose(60, 100, 20, yaw_deg=90, tilt_deg=5), 320, 180, 90)
    assert hidden.in_view and hidden.occluded and hidden.visible_fraction == 0
    away = w.fire_visibility(CameraPose(160, 40, 30, yaw_deg=180, tilt_deg=10), 320, 180, 90)
    assert not away.in_view


def test_position_errors_name_the_valid_range(world):
    with pytest.raises(ValueError, match=r"valid x is 0..530 m"):
        world.bounds.check((600, 10, 10))
    with pytest.raises(ValueError, match=r"valid sites are 0..9"):
        World.from_config(load(overrides=["world.fire_sites=10", "mission.fire_site=12"]))
