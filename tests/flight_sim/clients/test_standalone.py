"""A standalone ``flight-sim`` as PX4 SITL: vehicle 0 at PX4's default home, no fence but the one a
client uploads, flying beyond the modelled land; ``--world empty``; the start-up lines (issue 20)."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config import Config
from d3arc.geo import WORLD_ORIGIN
from flight_sim.app import empty_world
from flight_sim.sim import Ports, Simulation

from ..harness import Client
from .simproc import flight_sim, log_text

REPOSITION, CHANGE_MODE = mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
DLAT = 1 / 111195.0     # degrees per metre north on PX4's 6371 km sphere


def _arm_and_climb(c: Client, alt_m: float) -> None:
    c.drain()
    c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", alt_m, mavlink.MAV_PARAM_TYPE_REAL32)
    c.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    deadline = time.monotonic() + 20
    while c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavlink.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < deadline, "arming refused"
        time.sleep(0.3)
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
    c.wait("GLOBAL_POSITION_INT", 40, lambda m: m.relative_alt > (alt_m - 0.7) * 1000)


@pytest.mark.e2e
@pytest.mark.timeout(180)
def test_standalone_home_no_fence_and_beyond_the_world(tmp_path):
    base = 28340
    with flight_sim(tmp_path, "--vehicles", "1", "--world", "empty", base_port=base, listen_port=base + 40,
                    speed=5.0):
        c = Client(base)
        try:
            c.wait("HEARTBEAT", 20)
            c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                                    0, 0, 0, 0, 0, 0)
            home = c.wait("HOME_POSITION", 10)
            assert (home.latitude, home.longitude) == (round(WORLD_ORIGIN[0] * 1e7), round(WORLD_ORIGIN[1] * 1e7))
            assert abs(home.altitude / 1000 - WORLD_ORIGIN[2]) < 0.05
            _arm_and_climb(c, 10.0)
            # 400 m east of home is past the modelled world's east edge (265 m away): no fence there
            lat0, lon0 = home.latitude / 1e7, home.longitude / 1e7
            dlon = DLAT / math.cos(math.radians(lat0))
            assert c.command(REPOSITION, -1, CHANGE_MODE, 0, math.nan, lat0, lon0 + 400 * dlon,
                             WORLD_ORIGIN[2] + 10.0) == mavlink.MAV_RESULT_ACCEPTED
            c.wait("GLOBAL_POSITION_INT", 90, lambda m: (m.lon / 1e7 - lon0) / dlon > 390)
            # a fence the client uploads is kept: a 300 m inclusion circle round home refuses 400 m north
            items = [(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 300.0, 0, 0, 0,
                      home.latitude, home.longitude, 0.0)]
            assert c.upload_mission(items, mavlink.MAV_MISSION_TYPE_FENCE) == mavlink.MAV_MISSION_ACCEPTED
            assert c.command(REPOSITION, -1, CHANGE_MODE, 0, math.nan, lat0 + 400 * DLAT, lon0,
                             WORLD_ORIGIN[2] + 10.0) == mavlink.MAV_RESULT_DENIED
            assert c.command(REPOSITION, -1, CHANGE_MODE, 0, math.nan, lat0 + 100 * DLAT, lon0,
                             WORLD_ORIGIN[2] + 10.0) == mavlink.MAV_RESULT_ACCEPTED
            text = log_text(tmp_path)
            assert "PX4's default home 47.397742, 8.545594, 488 m AMSL" in text
            assert "world: empty" in text and f"telemetry logs: {tmp_path / 'tlogs'}" in text
        except BaseException:
            print(log_text(tmp_path)[-3000:])
            raise
        finally:
            c.close()


def test_empty_world_is_flat_treeless_and_fireless():
    config = Config()
    world = empty_world(config)
    assert len(world.forest) == 0 and world.fire is None
    heights = world.terrain_height([0.0, 100.0, 530.0, -500.0, 2000.0], [0.0, 300.0, 530.0, 50.0, -900.0])
    assert all(h == 0.0 for h in heights)      # level within the box and beyond it
    sim = Simulation(config, 2, world=world, ports=Ports(28400, 28440, 0, 0), network=False, standalone=True)
    try:
        v0, v1 = sim.vehicles
        assert v0.geo.to_geodetic(*v0.origin) == pytest.approx(WORLD_ORIGIN, abs=1e-9)
        assert v1.geo is v0.geo and v1.origin != v0.origin
        assert v0.inside_fence(-5000.0, 9000.0, 400.0)       # no fence of the box's
    finally:
        sim.close()


def test_a_mission_keeps_the_world_frame_and_box():
    config = Config()
    sim = Simulation(config, 1, world=empty_world(config), network=False)
    try:
        v = sim.vehicles[0]
        assert v.geo.to_geodetic(0.0, 0.0, 0.0) == pytest.approx(WORLD_ORIGIN, abs=1e-9)
        assert not v.inside_fence(-5.0, 100.0, 10.0)
    finally:
        sim.close()


def test_the_forest_start_up_line_says_how_tall_and_where_the_clearing_is():
    from flight_sim.app import describe_world

    config = Config()
    sim = Simulation(config, 1, network=False, standalone=True)
    try:
        forest, line = sim.world.forest, describe_world(sim, "forest")[0]
        assert f"{forest.height.min():.1f}-{forest.height.max():.1f} m tall" in line
        assert 7.0 < forest.height.min() < 8.0 and 21.0 < forest.height.max() <= 22.0
        bx, by = sim.world.base_station[:2]
        assert "14 m tree-free clearing" in line and f"({bx:.0f}, {by:.0f})" in line
    finally:
        sim.close()
