"""MAVSDK-Python's own examples run against the real ``flight-sim`` process through the package they are
written for: the gRPC-based MAVSDK-Python with its bundled ``mavsdk_server``, which PyPI now ships as
``mavsdk-grpc`` (``import mavsdk_grpc as mavsdk``; ``mavsdk`` 4.x is the native binding the stack uses).
The calls are the examples' own (takeoff_and_land.py, offboard_position_ned.py, mission.py), in one
flight one after the other: take off and land, offboard to NED positions with a yaw, a mission with
return to launch after it, until touchdown."""

from __future__ import annotations

import asyncio
import math

import pytest

from .simproc import run_client

mavsdk = pytest.importorskip("mavsdk_grpc")
from mavsdk_grpc.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk_grpc.offboard import PositionNedYaw  # noqa: E402

BASE, LISTEN, GRPC = 28840, 28880, 28851
SPEED = 4.0


async def _first(gen, pred, what: str, timeout: float):
    """The first item of an example's ``async for`` that satisfies ``pred`` (as the examples break)."""
    async def run():
        async for x in gen:
            if pred(x):
                return x
    try:
        return await asyncio.wait_for(run(), timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"timed out waiting for {what}") from None


async def examples():
    drone = mavsdk.System(port=GRPC)
    await drone.connect(system_address=f"udpin://127.0.0.1:{BASE}")
    try:
        await _first(drone.core.connection_state(), lambda s: s.is_connected, "connected", 20)
        await _first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok,
                     "global position estimate", 20)

        # takeoff_and_land.py
        await drone.action.set_takeoff_altitude(5.0)
        await drone.action.arm()
        await drone.action.takeoff()
        await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 4.5, "take-off to 5 m", 30)
        await drone.action.land()
        await _first(drone.telemetry.in_air(), lambda a: not a, "landed", 40)
        await _first(drone.telemetry.armed(), lambda a: not a, "auto-disarm after landing", 20)

        # offboard_position_ned.py
        await drone.action.arm()
        await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await drone.offboard.start()
        await drone.offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0))

        def at_5n(pv):
            p = pv.position
            return math.dist((p.north_m, p.east_m, p.down_m), (5.0, 0.0, -5.0)) < 0.5

        await _first(drone.telemetry.position_velocity_ned(), at_5n, "offboard 5 m north, 5 m up", 40)
        await _first(drone.telemetry.heading(), lambda h: abs((h.heading_deg - 90.0 + 180) % 360 - 180) < 3.0,
                     "offboard yaw 90", 20)
        await drone.offboard.stop()

        # mission.py: two waypoints, return to launch after the mission, until touchdown
        home = await _first(drone.telemetry.home(), lambda h: True, "home", 10)
        dlat = 1 / 111320.0
        dlon = dlat / math.cos(math.radians(home.latitude_deg))
        items = [MissionItem(home.latitude_deg + n * dlat, home.longitude_deg + e * dlon, 10.0, 6.0, True,
                             float("nan"), float("nan"), MissionItem.CameraAction.NONE, float("nan"),
                             float("nan"), float("nan"), float("nan"), float("nan"), MissionItem.VehicleAction.NONE)
                 for n, e in ((20.0, 0.0), (20.0, 20.0))]
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.mission.upload_mission(MissionPlan(items))
        await drone.mission.start_mission()
        await _first(drone.mission.mission_progress(), lambda mp: mp.current == mp.total == 2, "mission done", 60)
        assert await drone.mission.is_mission_finished()
        await _first(drone.telemetry.in_air(), lambda a: not a, "touchdown after RTL", 90)
        p = await _first(drone.telemetry.position(), lambda p: True, "position", 5)
        north = (p.latitude_deg - home.latitude_deg) / dlat
        east = (p.longitude_deg - home.longitude_deg) / dlon
        assert math.hypot(north, east) < 2.0, (north, east)        # back home
        return True
    finally:
        drone._stop_mavsdk_server()


@pytest.mark.e2e
@pytest.mark.timeout(300)
def test_mavsdk_python_examples_through_mavsdk_grpc(tmp_path):
    assert run_client(tmp_path, examples, 280, "--vehicles", "1", "--world", "empty", base_port=BASE,
                      listen_port=LISTEN, speed=SPEED)
