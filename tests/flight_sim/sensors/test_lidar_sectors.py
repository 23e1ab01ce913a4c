"""The LiDAR's bins see the nearest tree surface in their 10 degrees exactly, however thin it is."""

import math

import numpy as np

from flight_sim.sensors.lidar import Lidar, scan_headings_deg
from flight_sim.world import Tree, World


def test_a_conifer_tip_between_the_bin_centres_is_seen_at_its_distance():
    # A tip 0.2 m wide at 5 m, 4 degrees off bin 0's centre: a ray along each bin's centre passes
    # 0.35 m beside it, and the vehicle used to meet it before any ray did.
    tree = Tree(x=100 + 5.0 * math.sin(math.radians(4.0)), y=100 + 5.0 * math.cos(math.radians(4.0)), z=0.0,
                height=20.0, crown_base=5.0, crown_radius=3.0, trunk_radius=0.3)
    world = World.flat(size=(200, 200, 100), trees=[tree])
    z = 20.0 - 0.2 / 3.0 * 15.0          # where the cone's cross-section has a 0.2 m radius
    scan = Lidar(world, 6, 40.0).scan((100.0, 100.0, z), 0.0)
    assert abs(scan[0] - (5.0 - 0.2)) < 0.01 and scan.min() == scan[0]
    assert np.all(scan[2:35] == 40.0)     # it spans 1.7..6.3 degrees: bins 0 and 1 only
    # The ray along bin 0's centre alone misses it.
    assert world.ray_distance((100.0, 100.0, z), (0.0, 1.0, 0.0), 40.0) == 40.0


def test_a_disc_across_a_bin_edge_is_read_by_both_bins_at_the_edge_distance():
    # A trunk due 5 degrees east of north (the edge between bins 0 and 1), 6 m away.
    a = math.radians(5.0)
    world = World.flat(size=(200, 200, 100), trees=[Tree(x=100 + 6 * math.sin(a), y=100 + 6 * math.cos(a), z=0.0,
                                                         height=20.0, crown_base=12.0, crown_radius=3.0,
                                                         trunk_radius=0.3)])
    scan = world.lidar_scans([(100.0, 100.0, 5.0)], [0.0], 40.0)[0]
    assert abs(scan[0] - 5.7) < 1e-6 and abs(scan[1] - 5.7) < 1e-6
    assert np.all(scan[2:] == 40.0)
    # Turned by 180 degrees, the same trunk is behind: bins 18 and 19.
    turned = world.lidar_scans([(100.0, 100.0, 5.0)], [180.0], 40.0)[0]
    assert abs(turned[18] - 5.7) < 1e-6 and abs(turned[19] - 5.7) < 1e-6


def test_the_exact_bins_are_never_farther_than_a_dense_ray_scan():
    world = World.flat(size=(200, 200, 100), trees=[
        Tree(x=100 + dx, y=100 + dy, z=0.0, height=h, crown_base=4.0, crown_radius=r, trunk_radius=0.25)
        for dx, dy, h, r in ((3, 7, 16, 3.0), (-6, 2, 18, 3.5), (9, -9, 12, 2.0), (-2, -12, 22, 4.0))])
    for z in (2.0, 8.0, 14.0, 19.0):
        exact = world.lidar_scans([(100.0, 100.0, z)], [33.0], 40.0)[0]
        heads = np.radians(np.repeat(scan_headings_deg(33.0), 50) + np.tile(np.linspace(-5, 5, 50), 36))
        dirs = np.stack([np.sin(heads), np.cos(heads), np.zeros_like(heads)], axis=1)
        dense = world.ray_distances(np.broadcast_to([100.0, 100.0, z], dirs.shape), dirs, 40.0).reshape(36, 50).min(1)
        assert np.all(exact <= dense + 1e-6)
        assert np.all(dense - exact < 0.05)       # and no nearer than what is there


def test_straight_down_reads_what_a_downward_ray_meets():
    """``World.down_distances`` (the downward rangefinder, read exactly along the vertical) agrees
    with a ray cast straight down, over open ground, crowns and trunks' tops alike."""
    from d3arc.config import Config
    from flight_sim.world import World

    world = World.from_config(Config())
    rng = np.random.default_rng(7)
    f = world.forest
    trees = rng.choice(len(f.x), 60, replace=False)
    # Points over trees (off their axes by up to a crown radius) and anywhere near the base station.
    pts = [(f.x[k] + rng.uniform(-1, 1) * f.crown_radius[k] * 0.7, f.y[k] + rng.uniform(-1, 1) * f.crown_radius[k] * 0.7,
            f.z[k] + f.height[k] + rng.uniform(0.5, 15.0)) for k in trees]
    bx, by = world.base_station[:2]
    for _ in range(60):
        x, y = bx + rng.uniform(-100, 100), by + rng.uniform(-100, 100)
        pts.append((x, y, float(world.terrain_height(x, y)) + rng.uniform(1.0, 30.0)))
    pts = np.array(pts, float)
    exact = world.down_distances(pts, 40.0)
    cast = world.ray_distances(pts, np.tile([0.0, 0.0, -1.0], (len(pts), 1)), 40.0)
    # A sensor inside a crown reads 0 (it is in the tree); a ray cast from inside meets what lies beyond.
    outside = exact > 0.0
    assert outside.sum() > 100
    assert np.all(np.abs(exact - cast)[outside] < 0.05), np.max(np.abs(exact - cast)[outside])
    over_trees = exact[:len(trees)]
    assert np.all(over_trees < pts[:len(trees), 2] - world.terrain_height(pts[:len(trees), 0], pts[:len(trees), 1]) - 1.0)


def test_layers_below_the_horizon_see_a_tree_top_ahead_and_below():
    """A conifer's tip 0.8 m below the sensor, 3 m ahead: the level layer passes over it; the layer
    tilted down (the default LiDAR: 0 and -15 degrees) sees it, under 3 m away (horizontally)."""
    from d3arc.config import Config
    from flight_sim.world import World

    world = World.from_config(Config())
    f = world.forest
    k = int(f.height.argmax())
    ax, ay, apex = float(f.x[k]), float(f.y[k]), float(f.z[k] + f.height[k])
    origin = (ax, ay - 3.0, apex + 0.8)          # 3 m south of the axis, looking north (bin 0 at yaw 0)
    level = world.lidar_scans([origin], [0.0], 40.0)[0]
    tilted = world.lidar_scans([origin], [0.0], 40.0, (0.0, -15.0))[0]
    assert level[0] > 10.0, level[0]
    assert 2.0 < tilted[0] < 3.0, tilted[0]
    # Each bin reads the nearest over the layers: never farther than the level layer.
    assert np.all(tilted <= level + 1e-9)


def test_one_compiled_scan_is_exactly_the_terrain_cast_and_the_tree_sectors():
    """``World.lidar_scans`` and ``down_distances`` do in one compiled call per origin what the separate
    queries do: the terrain cast along each bin's centre (``Terrain.raycast``), the trees' sectors
    (``Forest.sector_distances``), the tree tops below (``Forest.top_below``); to the last bit."""
    from d3arc.config import Config
    from flight_sim.sensors.lidar import SCAN_STEP_DEG, scan_directions
    from flight_sim.world.world import RAY_STEPS

    world = World.from_config(Config())
    rng = np.random.default_rng(3)
    bx, by = world.base_station[:2]
    xy = np.column_stack([bx + rng.uniform(-150, 150, 40), by + rng.uniform(-150, 150, 40)])
    ground = world.terrain_height(xy[:, 0], xy[:, 1])
    origins = np.column_stack([xy, ground + rng.choice([0.5, 3.0, 12.0, 40.0], 40)])
    yaws = rng.uniform(0, 360, 40)
    layers = (-10.0, 0.0, 10.0)
    scans = world.lidar_scans(origins, yaws, 40.0, layers)
    downs = world.down_distances(origins, 40.0)
    f = world.forest
    for p, yaw, scan, down in zip(origins, yaws, scans, downs):
        along = [world.terrain.raycast(np.tile(p, (36, 1)), scan_directions(yaw, e), 40.0, **RAY_STEPS)
                 * math.cos(math.radians(e)) for e in layers]
        trees = f.sector_distances(*p, scan_headings_deg(yaw), SCAN_STEP_DEG / 2.0, 40.0, layers)
        t = np.minimum(np.min(along, axis=0), trees)
        assert np.array_equal(scan, np.where(np.isfinite(t), np.minimum(t, 40.0), 40.0))
        top = max(float(world.terrain_height(p[0], p[1])), f.top_below(p[0], p[1]))
        assert down == min(max(p[2] - top, 0.0), 40.0)
    assert (scans < 40.0).any() and (scans == 40.0).any() and (downs < 40.0).sum() > 20
