"""Where the agent puts its vehicle in the world: about the scenario's origin, and never 16 000 km off."""

from __future__ import annotations

import pytest

from d3arc.config import load
from d3arc.geo import WORLD_ORIGIN, GeoFrame, world_origin
from uav_agent.geo import HomeOutsideWorld, LocalFrame, check_home_in_world

ARDUPILOT_HOME = (-35.363261, 149.165230, 584.0)   # ArduPilot SITL's default home (CMAC)


def test_the_default_origin_is_the_one_missions_always_had():
    assert world_origin(load(None, []).world) == WORLD_ORIGIN


def test_home_is_placed_about_the_scenarios_origin():
    config = load(None, ["world.origin_lat_deg=-35.363261", "world.origin_lon_deg=149.16523",
                         "world.origin_alt_m=584"])
    origin = world_origin(config.world)
    home = GeoFrame(*origin).to_geodetic(120.0, 80.0, 3.0)
    frame = LocalFrame.from_home(home, origin)
    assert frame.home_enu == pytest.approx((120.0, 80.0, 3.0), abs=1e-6)
    check_home_in_world(frame, home, (530.0, 530.0), origin)


def test_a_home_far_from_the_world_is_refused_with_the_keys_to_set():
    # ArduPilot SITL at its default home, the scenario at PX4's: the error names the keys.
    frame = LocalFrame.from_home(ARDUPILOT_HOME, WORLD_ORIGIN)
    with pytest.raises(HomeOutsideWorld, match="world.origin_lat_deg"):
        check_home_in_world(frame, ARDUPILOT_HOME, (530.0, 530.0), WORLD_ORIGIN)
    # 4 km beyond the box is still a drone near its world (a take-off site outside the map)
    near = GeoFrame(*WORLD_ORIGIN).to_geodetic(-4000.0, 200.0, 0.0)
    check_home_in_world(LocalFrame.from_home(near, WORLD_ORIGIN), near, (530.0, 530.0), WORLD_ORIGIN)
