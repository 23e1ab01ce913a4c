"""Landing and collisions against the real ``flight-sim`` process, over pymavlink: take-off and landing
again and again in the default world end landed, disarmed and ready to arm (issue 20: the LiDAR's
tilted beams seeing the ground used to count as a collision), and flying into a tree is still a crash."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config import Config
from flight_sim.world import Tree, World

from ..harness import Client, running_sim, wait_until
from .simproc import flight_sim, log_text

ARM, TAKEOFF, LAND = (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
                      mavlink.MAV_CMD_NAV_LAND)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def _arm(c: Client, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    # the estimator needs a moment after start
    while c.command(ARM, 1) != mavlink.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < deadline, "arming refused"
        time.sleep(0.3)


@pytest.mark.e2e
@pytest.mark.timeout(240)
def test_repeated_landings_end_disarmed_and_rearmable(tmp_path):
    base = 28140
    texts: list[str] = []
    with flight_sim(tmp_path, "--vehicles", "1", base_port=base, listen_port=base + 40, speed=4.0):
        c = Client(base)
        try:
            c.wait("HEARTBEAT", 20)
            c.drain()
            c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
            c.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
            for flight in range(4):
                _arm(c)
                assert c.command(TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
                c.wait("GLOBAL_POSITION_INT", 40, lambda m: m.relative_alt > 3300)
                assert c.command(LAND, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
                # Landed (EXTENDED_SYS_STATE) and disarmed by PX4's COM_DISARM_LAND, never crashed.
                c.wait("EXTENDED_SYS_STATE", 60, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)
                end = time.monotonic() + 30
                while True:
                    m = c.m.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.5)
                    assert time.monotonic() < end, f"flight {flight}: not disarmed after landing"
                    if m is None:
                        continue
                    if m.get_type() == "STATUSTEXT":
                        texts.append(m.text)
                        assert "Crash" not in m.text, f"flight {flight}: {m.text}"
                        continue
                    assert m.system_status != mavlink.MAV_STATE_EMERGENCY, f"flight {flight}: EMERGENCY"
                    if not m.base_mode & ARMED:
                        break
            _arm(c)     # still armable after the last landing
            assert c.command(ARM, 0) == mavlink.MAV_RESULT_ACCEPTED
            assert sum("auto disarm on land" in t for t in texts) == 4
        except BaseException:
            print(log_text(tmp_path)[-3000:])
            raise
        finally:
            c.close()


def test_flying_into_a_tree_is_a_crash(tmp_path):
    """The body meeting a crown is a collision, found from the geometry (no LiDAR reading involved)."""
    world = World.flat((100.0, 100.0, 60.0), trees=[Tree(40.0, 40.0, 0.0, height=16.0, crown_base=4.0,
                                                          crown_radius=3.5)], base_station=(40.0, 15.0))
    port = 28240
    with running_sim(world, port, n=1, speed=5.0, config=Config(), spawn=[(40.0, 15.0)]) as sim:
        c = Client(port)
        try:
            c.wait("HEARTBEAT", 5)
            v = sim.vehicles[0]
            c.drain()
            c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 8.0, mavlink.MAV_PARAM_TYPE_REAL32)
            c.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
            _arm(c)
            assert c.command(TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
            wait_until(lambda: v.commander.mode == "HOLD" and v.position()[2] > 7.3, 30, "takeoff")
            # north through the crown at 8 m (2.3 m wide there)
            lat, lon, _ = v.geo.to_geodetic(40.0, 70.0, 0.0)
            assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0,
                             math.nan, lat, lon, v.geo.alt0_m + 8.0) == mavlink.MAV_RESULT_ACCEPTED
            wait_until(lambda: v.commander.crashed, 30, "crash")
            assert any("collision with a tree" in t for _, t in v.statustexts)
            assert 36.0 < v.position()[1] < 40.0      # at the crown's south face, not through it
            hb = c.wait("HEARTBEAT", 3, fresh=True)
            assert hb.system_status == mavlink.MAV_STATE_EMERGENCY and not hb.base_mode & ARMED
            assert c.command(ARM, 1) == mavlink.MAV_RESULT_DENIED
        finally:
            c.close()


def test_body_contact_geometry():
    world = World.flat((60.0, 60.0, 60.0), trees=[Tree(30.0, 30.0, 0.0, height=16.0, crown_base=4.0,
                                                        crown_radius=3.5, trunk_radius=0.3)])
    assert world.body_contact(30.0, 25.0, 8.0, 0.35, 0.12) == ""            # 5 m south of the axis
    assert world.body_contact(30.0, 28.0, 8.0, 0.35, 0.12) == "tree"        # inside the crown's 2.3 m
    assert world.body_contact(30.0, 29.5, 2.0, 0.35, 0.12) == "tree"        # under the crown: the trunk
    assert world.body_contact(30.0, 29.0, 2.0, 0.35, 0.12) == ""            # beside the trunk
    assert world.body_contact(30.0, 30.2, 16.5, 0.35, 0.12) == ""           # above the apex
    assert world.body_contact(30.0, 30.2, 16.05, 0.35, 0.12) == "tree"      # feet on the apex
    assert world.body_contact(10.0, 10.0, 0.12, 0.35, 0.12) == ""           # standing on flat ground
    assert world.body_contact(10.0, 10.0, -0.01, 0.35, 0.12) == "terrain"   # the ground above its rim
