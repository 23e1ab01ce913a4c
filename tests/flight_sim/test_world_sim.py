"""The simulator on the scenario's real world: spawn near the base station and apart, standing on the
terrain, LiDAR ranges from the world; the geodetic projection is PX4's and round-trips."""

from __future__ import annotations

import math

import pytest

from d3arc.config import Config
from flight_sim.geo import GeoFrame


def test_geo_round_trip_and_scale():
    g = GeoFrame()
    for x, y, z in ((0.0, 0.0, 0.0), (530.0, 530.0, 165.0), (123.4, 456.7, 20.0)):
        lat, lon, alt = g.to_geodetic(x, y, z)
        assert g.to_local(lat, lon, alt) == pytest.approx((x, y, z), abs=1e-6)
    lat, _, _ = g.to_geodetic(0.0, 111.19508, 0.0)     # 1/1000 of a degree of arc on PX4's sphere
    assert lat - g.lat0_deg == pytest.approx(0.001, rel=1e-5)


def test_vehicles_spawn_on_the_world_terrain():
    world_mod = pytest.importorskip("flight_sim.world")
    from flight_sim.sim import Simulation
    cfg = Config()
    sim = Simulation(cfg, 3, network=False)
    try:
        assert isinstance(sim.world, world_mod.World)
        bx, by = sim.world.base_station[:2]
        pts = [v.position() for v in sim.vehicles]
        for i, (x, y, _) in enumerate(pts):
            assert math.hypot(x - bx, y - by) < 60.0
            for j in range(i):
                assert math.hypot(x - pts[j][0], y - pts[j][1]) > 3.5
        sim.step_until(3.0)
        for v in sim.vehicles:
            s = v.body.state
            assert s.on_ground and abs(v.body.height_above_ground) < 0.03
            assert s.ground_z == pytest.approx(float(sim.world.terrain_height(s.x, s.y)), abs=0.05)
            assert len(v.lidar_ranges) == cfg.sensing.lidar_count
            assert all(0.0 < r <= cfg.sensing.lidar_range_m for r in v.lidar_ranges)
            assert v.commander.gps_ok and not v.commander.crashed
    finally:
        sim.close()


def test_two_vehicles_that_meet_both_crash():
    from .conftest import FlatWorld
    from flight_sim.autopilot import flavour as F
    from flight_sim.sim import Simulation
    sim = Simulation(Config(), 2, world=FlatWorld(0.0), network=False, spawn=[(40.0, 40.0), (46.0, 40.0)])
    try:
        sim.step_until(1.5)
        for v in sim.vehicles:
            v.params.set("MIS_TAKEOFF_ALT", 5.0)
            assert v.commander.arm(sim.t, False) == 0
            v.commander.set_mode(F.TAKEOFF, sim.t)
        sim.step_until(10.0)
        a, b = sim.vehicles
        a.navigator.reposition(46.0, 40.0, 5.0, math.nan, math.nan)     # into the other one
        sim.step_until(16.0)
        assert a.commander.crashed and b.commander.crashed
        assert any("collision with vehicle 2" in t for _, t in a.statustexts)
    finally:
        sim.close()


def test_the_downward_sensor_reads_the_ground_below_and_a_tree_top():
    from .conftest import FlatWorld
    from flight_sim.autopilot import flavour as F
    from flight_sim.sim import Simulation
    sim = Simulation(Config(), 1, world=FlatWorld(0.0), network=False)
    try:
        v = sim.vehicles[0]
        sim.step_until(1.5)
        v.params.set("MIS_TAKEOFF_ALT", 6.0)
        assert v.commander.arm(sim.t, False) == 0
        v.commander.set_mode(F.TAKEOFF, sim.t)
        sim.step_until(12.0)
        # From the sensor (at the body's centre) straight down to the flat ground.
        assert v.body.state.z > 5.0
        assert v.range_down == pytest.approx(v.body.state.z, abs=0.1)
    finally:
        sim.close()
    # In the real world, above a tree it reads the crown's tip, not the ground under it.
    from flight_sim.world import World
    world = World.from_config(Config())
    f = world.forest
    k = int(f.height.argmax())
    tip = (float(f.x[k]), float(f.y[k]), float(f.z[k] + f.height[k]))
    down = world.ray_distances([(tip[0], tip[1], tip[2] + 1.5)], [(0.0, 0.0, -1.0)], 40.0)[0]
    assert down == pytest.approx(1.5, abs=0.05)


def test_without_a_downward_sensor_none_is_cast():
    from d3arc.config import load

    from .conftest import FlatWorld
    from flight_sim.sim import Simulation
    sim = Simulation(load(None, ["sensing.rangefinder_down=false"]), 1, world=FlatWorld(0.0), network=False)
    try:
        sim.step_until(1.0)
        assert sim.vehicles[0].range_down is None
    finally:
        sim.close()
