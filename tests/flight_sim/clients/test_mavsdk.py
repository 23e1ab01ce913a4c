"""End to end with MAVSDK 4.x against the real ``flight-sim`` process (1 vehicle, then 3 at once):
connect, health, set MIS_TAKEOFF_ALT, arm, take off to 10 m, offboard to a NED position with a yaw,
gimbal discovery and tilt read-back, land, disarm.

Ports are PX4's layout shifted by +10000 so this test never meets another engineer's simulator; the
client listens on loopback only."""

from __future__ import annotations

import asyncio
import math

import pytest

from .simproc import flight_sim, log_text

pytest.importorskip("mavsdk")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync, OrbitYawBehavior  # noqa: E402
from mavsdk.asyncio.plugins.gimbal import ControlMode, GimbalAsync, GimbalMode, SendMode  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission.mission import MissionItem, MissionPlan  # noqa: E402

BASE, LISTEN = 24540, 24580
SPEED = 3.0


async def _until(what: str, fn, timeout: float, period: float = 0.1):
    end = asyncio.get_running_loop().time() + timeout
    last = None
    while asyncio.get_running_loop().time() < end:
        try:
            last = await fn()
            if last:
                return last
        except Exception as e:  # telemetry not there yet
            last = e
        await asyncio.sleep(period)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


async def fly_one(i: int, target=(6.0, -4.0, -10.0, 90.0)):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{BASE + i}")
        s = await m.first_autopilot(timeout_s=15.0)
        assert s is not None, "no autopilot"
        assert await s.get_system_id() == i + 1
        tel, act, par, off, gim = (TelemetryAsync(s), ActionAsync(s), ParamAsync(s), OffboardAsync(s), GimbalAsync(s))

        async def healthy():
            h = await tel.health()
            return h.is_global_position_ok and h.is_home_position_ok and h.is_armable

        await _until("health", healthy, 20)
        await par.set_param_float("MIS_TAKEOFF_ALT", 10.0)
        assert abs(await par.get_param_float("MIS_TAKEOFF_ALT") - 10.0) < 1e-3
        await act.arm()
        await act.takeoff()

        async def at_10m():
            return (await tel.position()).relative_altitude_m > 9.5

        await _until("takeoff to 10 m", at_10m, 30)

        n, e, d, yaw = target
        await off.set_position_ned(PositionNedYaw(n, e, d, yaw))
        await off.start()

        async def reached():
            p = (await tel.position_velocity_ned()).position
            hdg = (await tel.heading()).heading_deg
            return (math.dist((p.north_m, p.east_m, p.down_m), (n, e, d)) < 0.5
                    and abs((hdg - yaw + 180) % 360 - 180) < 3.0)

        await _until("offboard position and yaw", reached, 30)

        async def gimbal_id():
            gl = await gim.gimbal_list()
            return gl.gimbals[0].gimbal_id if gl.gimbals else None

        gid = await _until("gimbal discovery", gimbal_id, 15)
        await gim.take_control(gid, ControlMode.PRIMARY)
        await gim.set_angles(gid, 0.0, -45.0, 0.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)

        async def tilted():
            a = await gim.get_attitude(gid)
            return abs(a.euler_angle_forward.pitch_deg + 45.0) < 1.0

        await _until("gimbal tilt -45", tilted, 15)

        await off.stop()
        await act.land()

        async def on_ground():
            return not await tel.in_air()

        await _until("landing", on_ground, 60)
        await act.disarm()      # PX4 would also disarm by itself COM_DISARM_LAND after touchdown

        async def disarmed():
            return not await tel.armed()

        await _until("disarmed", disarmed, 10)
        return True


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_mavsdk_one_vehicle(tmp_path):
    with flight_sim(tmp_path, "--vehicles", "1", base_port=BASE, listen_port=LISTEN, speed=SPEED):
        try:
            assert asyncio.run(asyncio.wait_for(fly_one(0), 100))
        except BaseException:
            print(log_text(tmp_path)[-4000:])
            raise
    tlog = tmp_path / "tlogs" / "vehicle1.tlog"
    assert tlog.stat().st_size > 10000


@pytest.mark.e2e
@pytest.mark.timeout(150)
def test_mavsdk_three_vehicles_at_once(tmp_path):
    async def all_three():
        return await asyncio.gather(*(fly_one(i, (5.0 + 2 * i, 3.0, -10.0 - i, 45.0 * (i + 1))) for i in range(3)))

    with flight_sim(tmp_path, "--vehicles", "3", base_port=BASE, listen_port=LISTEN, speed=SPEED):
        try:
            assert all(asyncio.run(asyncio.wait_for(all_three(), 130)))
        except BaseException:
            print(log_text(tmp_path)[-4000:])
            raise


async def mission_then_goto():
    """MAVSDK's mission plugin as its own examples use it: waypoints with a speed (MAVSDK adds a
    DO_CHANGE_SPEED after each) and return to launch after the mission; then goto_location with a
    heading; then do_orbit. The plugin calls the mission finished from PX4's MISSION_ITEM_REACHED for every
    item and MISSION_CURRENT's COMPLETE state; goto's heading travels in radians in DO_REPOSITION's param4."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{BASE}")
        s = await m.first_autopilot(timeout_s=15.0)
        assert s is not None, "no autopilot"
        tel, act, mis = TelemetryAsync(s), ActionAsync(s), MissionAsync(s)

        async def healthy():
            h = await tel.health()
            return h.is_global_position_ok and h.is_home_position_ok and h.is_armable

        await _until("health", healthy, 20)
        home = await tel.home()
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        dlat, dlon = 1 / 111320.0, 1 / (111320.0 * math.cos(math.radians(lat0)))
        # 40 m above home: over the canopy around the base station.
        items = [MissionItem(latitude_deg=lat0 + n * dlat, longitude_deg=lon0 + e * dlon, relative_altitude_m=40.0,
                             speed_m_s=8.0, is_fly_through=True, acceptance_radius_m=2.0)
                 for n, e in ((25.0, 0.0), (25.0, 25.0))]
        await mis.set_return_to_launch_after_mission(True)
        await mis.upload_mission(MissionPlan(items))
        await act.arm()
        await mis.start_mission()

        async def finished():
            return await mis.is_mission_finished()

        await _until("mission finished", finished, 60)
        progress = await mis.mission_progress()
        assert (progress.current, progress.total) == (2, 2)

        await act.goto_location(lat0 - 20 * dlat, lon0 + 10 * dlon, home.absolute_altitude_m + 40.0, 135.0)

        async def there_facing_135():
            p = await tel.position()
            hdg = (await tel.heading()).heading_deg
            return (abs((p.latitude_deg - lat0) / dlat + 20) < 1.0 and abs((p.longitude_deg - lon0) / dlon - 10) < 1.0
                    and abs((hdg - 135.0 + 180) % 360 - 180) < 3.0)

        await _until("goto_location with a heading", there_facing_135, 60)

        # do_orbit round a point 15 m north of home (MAV_CMD_DO_ORBIT, AMSL altitude).
        await act.do_orbit(12.0, 3.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat0 + 15 * dlat, lon0,
                           home.absolute_altitude_m + 40.0)

        async def orbiting():
            p = await tel.position()
            r = math.hypot((p.latitude_deg - lat0) / dlat - 15.0, (p.longitude_deg - lon0) / dlon)
            return abs(r - 12.0) < 0.7 and (await tel.velocity_ned()).north_m_s ** 2 > 0.25

        await _until("on the orbit", orbiting, 60)
        return True


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_mavsdk_mission_with_speeds_and_rtl_finishes_goto_keeps_its_heading_and_orbit_circles(tmp_path):
    with flight_sim(tmp_path, "--vehicles", "1", base_port=BASE, listen_port=LISTEN, speed=6.0):
        try:
            assert asyncio.run(asyncio.wait_for(mission_then_goto(), 100))
        except BaseException:
            print(log_text(tmp_path)[-4000:])
            raise
