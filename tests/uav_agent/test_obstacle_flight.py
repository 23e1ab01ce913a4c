"""A tree in the way: the obstacle check stops a real flight-sim vehicle short of it, and a tree below:
the downward distance sensor stops a descent onto its top.

The vehicle spawns 20 m west of a 20.6 m conifer (world seed 7, tree 10249; nothing else within its
crown radius + 2 m of the path), climbs into the height of its crown, turns its nose (LiDAR 0) east and
is commanded 35 m east, through the tree. The in-flight check (sd_min + stopping distance) must cut the
move, and the vehicle must come to rest in the air, uncrashed, about sd_min from the crown.
"""

from __future__ import annotations

import contextlib
import time

import pytest

from .agent_simproc import flight_sim

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

BASE, LISTEN = 34575, 34615
SPEED = 4.0
TREE_XY, SPAWN_XY, CROWN_RADIUS_M = (331.9, 446.1), (311.9, 446.1), 4.7
ALTITUDE_M = 9.0   # above home: 2.5 m above the crown base, where the crown is widest


class ScaledClock:
    """The wall clock run ``speed`` times faster, as flight-sim --speed runs its vehicles."""

    def __init__(self, speed: float):
        self.speed, self.t0 = speed, time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self.t0) * self.speed

    def sleep(self, dt: float) -> None:
        time.sleep(max(0.0, dt) / self.speed)

    def sleep_until(self, t: float) -> None:
        self.sleep(t - self.now())


@contextlib.contextmanager
def airborne(tmp_path, altitude_m: float):
    """A flight-sim vehicle spawned west of the tree, armed and hovering ``altitude_m`` above home, as
    the agent's Vehicle on this test's scaled wall clock."""
    from uav_agent.autopilot import open_link
    from uav_agent.motion import Vehicle
    from uav_agent.runner import LinkRunner

    spawn = f"{SPAWN_XY[0]},{SPAWN_XY[1]}"
    with flight_sim(tmp_path, "--vehicles", "1", "--spawn", spawn, base_port=BASE, listen_port=LISTEN, speed=SPEED):
        runner = LinkRunner()
        link = open_link("px4", f"udpin://127.0.0.1:{BASE}", system_id=1)
        try:
            runner.call(link.connect(), 30)
            runner.call(link.wait_healthy(30), 40)
            runner.call(link.arm(), 40)
            runner.call(link.takeoff(altitude_m, timeout_s=60), 70)
            vehicle = Vehicle(runner, link, ScaledClock(SPEED))
            vehicle.calibrate(same_clock=False)
            yield vehicle
        finally:
            runner.call(link.close(), 10)
            runner.close()


def test_in_flight_obstacle_check_stops_short_of_a_tree(tmp_path):
    from d3arc.config import load
    from uav_agent.motion import fly

    config = load(None, [])
    assert config.world.seed == 7, "the tree was picked from world seed 7"
    with airborne(tmp_path, ALTITUDE_M) as vehicle:
        here = vehicle.sample()
        sd_min = config.sensing.safety_distance_m
        half = 180.0 / config.sensing.lidar_count
        turn = fly(vehicle, here.position, 90.0, 0.0, safety_distance_m=sd_min, time_limit_s=30.0,
                   sector_half_fov_deg=half)
        assert turn.reached
        start = turn.final
        target = (start.north_m, start.east_m + 35.0, start.down_m)
        move = fly(vehicle, target, 90.0, 0.0, safety_distance_m=sd_min, time_limit_s=40.0,
                   sector_half_fov_deg=half)
        settled = vehicle.sample()
        ranges = vehicle.ranges()

    assert move.suppressions, "the tree did not stop the move"
    assert 0 in {r.sensor_id for c in move.suppressions for r in c.blocking}, "LiDAR 0 (the nose) saw it"
    flown_east = settled.east_m - start.east_m
    to_crown = 20.0 - CROWN_RADIUS_M
    # Stopped before the crown, not at the 35 m target: sd_min from the crown, give or take the braking.
    assert 5.0 < flown_east < to_crown - 0.5, flown_east
    assert settled.armed and settled.altitude_m == pytest.approx(ALTITUDE_M, abs=1.5)
    nose = min(r.distance_m for r in ranges.readings if r.sensor_id == 0)
    assert nose > 1.0, nose
    print(f"stopped {flown_east:.1f} m east of the start, LiDAR 0 at {nose:.1f} m; suppressed "
          f"{move.suppressed_m:.1f} m of 35 m ({len(move.suppressions)} cut(s))")


def test_downward_sensor_stops_a_descent_onto_a_tree_top(tmp_path):
    """Over the same conifer, above every crown around it (its apex 21.9 m above home), the vehicle is
    commanded 12 m straight down, into the tree. The level LiDARs see nothing up there; the downward
    sensor must stop the descent in the air above the apex (without it the vehicle flies into the
    crown's tip and crashes)."""
    from d3arc.config import load
    from flight_sim.world import World
    from uav_agent.motion import fly

    config = load(None, [])
    world = World.from_config(config)
    f = world.forest
    k = int(((f.x - TREE_XY[0]) ** 2 + (f.y - TREE_XY[1]) ** 2).argmin())
    apex_above_home = float(f.z[k] + f.height[k] - world.terrain_height(*SPAWN_XY))
    assert 21.0 < apex_above_home < 23.0, "the tree was picked from world seed 7"
    cruise = apex_above_home + 5.0
    with airborne(tmp_path, cruise) as vehicle:
        sd_min = config.sensing.safety_distance_m
        half = 180.0 / config.sensing.lidar_count
        here = vehicle.sample()
        over = fly(vehicle, (here.north_m + float(f.y[k]) - SPAWN_XY[1], here.east_m + float(f.x[k]) - SPAWN_XY[0],
                             here.down_m), 90.0, 0.0, safety_distance_m=sd_min, time_limit_s=40.0,
                   sector_half_fov_deg=half)
        assert over.reached and not over.suppressions, "something in the way up there"
        start = over.final
        down = fly(vehicle, (start.north_m, start.east_m, start.down_m + 12.0), 90.0, 0.0,
                   safety_distance_m=sd_min, time_limit_s=40.0, sector_half_fov_deg=half)
        settled = vehicle.sample()

    below = config.sensing.lidar_count            # the downward sensor's id: after the LiDARs
    assert down.suppressions, "nothing stopped the descent"
    assert below in {r.sensor_id for c in down.suppressions for r in c.blocking}, "the downward sensor saw it"
    assert settled.armed, "the vehicle crashed into the tree"
    # In the air above the apex, not in the crown. Not quite sd_min: on this test's wall clock (4x) the
    # agent reacts a little later than the guard counts on (measured: 1.3 m above the apex).
    clearance = settled.altitude_m - apex_above_home
    assert clearance > 0.5, clearance
    assert settled.altitude_m < cruise - 1.0, "it did not descend at all"
    print(f"descent stopped {clearance:.1f} m above the tree top ({cruise - settled.altitude_m:.1f} m of 12 m flown)")
