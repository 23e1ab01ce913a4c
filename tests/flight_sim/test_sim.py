"""The simulator on the scenario's real world: spawn near the base station and apart, standing on the
terrain, LiDAR ranges from the world; the geodetic projection is PX4's and round-trips."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config import Config
from d3arc.geo import GeoFrame


def test_geo_round_trip_and_scale():
    g = GeoFrame()
    for x, y, z in ((0.0, 0.0, 0.0), (530.0, 530.0, 165.0), (123.4, 456.7, 20.0)):
        lat, lon, alt = g.to_geodetic(x, y, z)
        assert g.to_local(lat, lon, alt) == pytest.approx((x, y, z), abs=1e-6)
    lat, _, _ = g.to_geodetic(0.0, 111.19508, 0.0)     # 1/1000 of a degree of arc on PX4's sphere
    assert lat - g.lat0_deg == pytest.approx(0.001, rel=1e-5)


def test_the_world_origin_is_the_scenarios_in_a_mission_and_standalone():
    """A mission's world origin is ``world.origin_*`` (default PX4's home, so missions stay as they
    were); standalone, vehicle 0's spawn point is there instead, as SITL starts at its home."""
    from d3arc.config import load
    from d3arc.geo import WORLD_ORIGIN
    from flight_sim.sim import Simulation
    ardupilot_home = (-35.363261, 149.16523, 584.0)
    cfg = load(None, [f"world.origin_{k}={v}" for k, v in zip(("lat_deg", "lon_deg", "alt_m"), ardupilot_home)])
    for config, origin in ((Config(), WORLD_ORIGIN), (cfg, ardupilot_home)):
        sim = Simulation(config, 1, network=False)
        try:
            assert sim.geo.to_geodetic(0.0, 0.0, 0.0) == pytest.approx(origin, abs=1e-9)
        finally:
            sim.close()
        sim = Simulation(config, 1, network=False, standalone=True)
        try:
            assert sim.geo.to_geodetic(*sim.vehicles[0].origin) == pytest.approx(origin, abs=1e-9)
        finally:
            sim.close()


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


def take_off_all(sim, altitude_m: float) -> None:
    """Arm every vehicle after 1.5 s on the ground (GPS and estimator settled) and start its take-off."""
    from flight_sim.autopilot import flavour as F
    sim.step_until(1.5)
    for v in sim.vehicles:
        v.params.set("MIS_TAKEOFF_ALT", altitude_m)
        assert v.commander.arm(sim.t, False) == mavlink.MAV_RESULT_ACCEPTED
        v.commander.set_mode(F.TAKEOFF, sim.t)


def test_two_vehicles_that_meet_both_crash():
    from .conftest import FlatWorld
    from flight_sim.sim import Simulation
    sim = Simulation(Config(), 2, world=FlatWorld(0.0), network=False, spawn=[(40.0, 40.0), (46.0, 40.0)])
    try:
        take_off_all(sim, 5.0)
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
        assert v.commander.arm(sim.t, False) == mavlink.MAV_RESULT_ACCEPTED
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


def _fly_three(alone: bool):
    """Three vehicles in the real world taking off, then two flying into each other among the trees and
    the third away, stepped in 0.1 s calls: the trace of every vehicle's state and LiDAR, the calls in
    which the vehicles were stepped one by one, and what each vehicle said last."""
    from flight_sim.sim import Simulation
    sim = Simulation(Config(), 3, network=False)
    trace, alone_calls, done = [], 0, []
    try:
        take_off_all(sim, 8.0)
        goals = [(-20.0, 0.0), (5.0, -20.0), (0.0, 20.0)]
        for k in range(200):
            if k == 90:
                for v, (dx, dy) in zip(sim.vehicles, goals):
                    x, y, z = v.position()
                    v.navigator.reposition(x + dx, y + dy, z + 20.0, math.nan, math.nan)
            t_to = round(sim.t + 0.1, 6)
            if alone:
                done.clear()
                frame = sim._frame
                sim.step_until(t_to, order=[2, 0], on_vehicle_done=lambda i: done.append((i, sim.vehicles[i].t)))
                assert sim._frame == frame + 20 and sim.t == pytest.approx(t_to)
                assert sorted(i for i, _ in done) == [0, 1, 2]
                assert all(t == pytest.approx(t_to) for _, t in done)
                alone_calls += [i for i, _ in done[:2]] == [2, 0]
            else:
                sim.step_until(t_to)
            for v in sim.vehicles:
                s = v.body.state
                trace.append((s.x, s.y, s.z, s.vx, s.vy, s.vz, s.roll, s.pitch, s.yaw, tuple(v.lidar_scan),
                              v.range_down, v.commander.crashed))
        last_words = [v.statustexts[-1][1] for v in sim.vehicles]
    finally:
        sim.close()
    return trace, alone_calls, last_words


def test_vehicles_stepped_one_by_one_move_exactly_as_interleaved():
    """The lockstep master's early release (flight_sim/mission_host.py) steps each vehicle alone
    through a grant's frames when they cannot meet: the very same states, frame for frame, and the same
    collision when two of them do meet (stepped interleaved as they close in)."""
    interleaved, _, said = _fly_three(alone=False)
    alone, alone_calls, said_alone = _fly_three(alone=True)
    assert alone == interleaved
    assert said_alone == said
    assert "collision with vehicle 2" in said[0] and "collision with vehicle 1" in said[1]
    assert "Crash" not in said[2]
    # Apart for most calls (stepped one by one, in the order asked), not while the two closed in.
    assert 150 < alone_calls < 200


def test_vehicles_that_could_meet_are_stepped_interleaved():
    from .conftest import FlatWorld
    from flight_sim.sim import Simulation
    sim = Simulation(Config(), 2, world=FlatWorld(0.0), network=False, spawn=[(40.0, 40.0), (43.0, 40.0)])
    try:
        assert sim._cannot_meet(0.1)          # 3 m apart, at rest: 0.14 m of reach each in 0.1 s
        assert not sim._cannot_meet(0.4)      # but 2.3 m each in 0.4 s
        sim.vehicles[0].body.state.vx = 12.0  # 1.2 m more in 0.1 s: within the 1 m margin
        assert not sim._cannot_meet(0.1)
        sim.vehicles[0].body.state.vx = 0.0
        calls = []
        sim.step_until(0.4, order=[1], on_vehicle_done=lambda i: calls.append((i, sim.vehicles[0].t, sim.vehicles[1].t)))
        # Interleaved: both at the end, every vehicle already there when the first is released.
        assert [c[0] for c in calls] == [0, 1] and all(c[1:] == pytest.approx((0.4, 0.4)) for c in calls)
    finally:
        sim.close()
