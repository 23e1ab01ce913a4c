"""The agent's autopilot link flying a real ``flight-sim`` vehicle over MAVLink (MAVSDK 4 on loopback).

PX4 flavour: connect, health, arm, take off to 10 m (ending in OFFBOARD), gimbal tilt, stamped
telemetry, the six LiDARs, an offboard move with a yaw whose duration is measured on the vehicle's
clock, hold, land. Ports 34540+/34580+ keep it away from other engineers' simulators.
"""

from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import common as mavlink

from uav_agent.autopilot import AutopilotError, NoGimbal, open_link
from uav_agent.autopilot.telemetry import yaw_error_deg
from uav_agent.autopilot.px4 import PX4_OFFBOARD

from ..agent_simproc import flight_sim

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

BASE, LISTEN = 34540, 34580
SPEED = 4.0


async def _fly_px4(url: str, own_transport: bool):
    link = open_link("px4", url, system_id=1)
    await link.connect()
    try:
        # udpin: the link's own socket under MAVSDK, which decodes what the link acts on; any other
        # URL (serial, TCP, udpout): MAVSDK's own connection, and MavlinkDirect brings the messages.
        assert (link.transport is not None) == own_transport
        await link.wait_healthy(30)
        assert link.home is not None
        await link.arm()
        reached = await link.takeoff(10.0, timeout_s=60)
        assert reached.altitude_m >= 9.5 and reached.armed
        assert link.custom_mode == PX4_OFFBOARD

        await link.set_gimbal(45.0)
        tilted = await link.wait_until(lambda s: abs(s.gimbal_tilt_deg - 45.0) < 2.0, 20, "gimbal tilt 45")
        assert tilted.gimbal_tilt_deg == pytest.approx(45.0, abs=2.0)

        # Telemetry is stamped on the vehicle's clock and asked for by stamp.
        now = await link.telemetry()
        later = await link.telemetry(after_ms=now.time_boot_ms + 500)
        assert later.time_boot_ms >= now.time_boot_ms + 500

        ranges = await link.wait_ranges(after_ms=now.time_boot_ms)
        lidars = [r for r in ranges.readings if r.sensor_id < 6]
        assert sorted(r.sensor_id for r in lidars) == list(range(6))
        assert [round(r.bearing_deg) % 360 for r in sorted(lidars, key=lambda r: r.sensor_id)] == \
            [0, 60, 120, 180, 240, 300]

        start = await link.telemetry()
        goal = (start.north_m + 8.0, start.east_m - 5.0, -12.0)
        await link.set_position_ned(*goal, yaw_deg=90.0)
        arrived = await link.wait_until(
            lambda s: s.distance_to(*goal) < 0.5 and yaw_error_deg(s.yaw_deg, 90.0) < 5.0, 60, "goal")
        flown_s = (arrived.time_boot_ms - start.time_boot_ms) / 1000.0
        # 9.4 m at the 5 m/s cruise speed is >= 1.9 s of the vehicle's clock, whatever the wall speed-up.
        assert 1.8 < flown_s < 20.0, flown_s

        held = await link.hold()
        settled = await link.telemetry(after_ms=held.time_boot_ms + 2000)
        assert settled.distance_to(*held.position) < 1.0

        await link.land(timeout_s=90)
        assert (await link.telemetry()).altitude_m < 1.0
        return flown_s
    finally:
        await link.close()


@pytest.mark.parametrize("url", [f"udpin://127.0.0.1:{BASE}", f"udpout://127.0.0.1:{LISTEN}"])
def test_px4_link_flies_a_flight_sim_vehicle(tmp_path, url):
    with flight_sim(tmp_path, "--vehicles", "1", base_port=BASE, listen_port=LISTEN, speed=SPEED):
        flown_s = asyncio.run(_fly_px4(url, own_transport=url.startswith("udpin")))
    print(f"offboard move of 9.4 m + 90 deg yaw ({url}): {flown_s:.2f} s on the vehicle's clock")


def test_px4_flavour_refuses_an_ardupilot_vehicle(tmp_path):
    async def connect():
        link = open_link("px4", f"udpin://127.0.0.1:{BASE + 1}", system_id=1)
        try:
            await link.connect()
        finally:
            await link.close()

    with flight_sim(tmp_path, "--vehicles", "1", "--flavour", "ardupilot", base_port=BASE + 1,
                    listen_port=LISTEN + 1, speed=SPEED):
        with pytest.raises(AutopilotError, match="not PX4"):
            asyncio.run(connect())


async def _fly_ardupilot(port: int):
    link = open_link("ardupilot", f"udpin://127.0.0.1:{port}", system_id=1)
    await link.connect()
    try:
        # ArduPilot streams nothing unasked: the link's requests are what make telemetry flow, at the
        # rates asked (20 Hz), though it refuses OBSTACLE_DISTANCE, which it never sends: that refusal
        # once made the link reset every stream to 10 Hz with REQUEST_DATA_STREAM(ALL).
        await link.wait_healthy(60)
        first = await link.telemetry()
        last = await link.telemetry(after_ms=first.time_boot_ms + 2000)
        stamps = [s.time_boot_ms for s in link._feed._history
                  if first.time_boot_ms <= s.time_boot_ms <= last.time_boot_ms]
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000.0)   # 20 Hz on a 50 Hz grid: 40 / 60 ms
        assert 18.0 <= rate <= 22.0 and max(b - a for a, b in zip(stamps, stamps[1:])) <= 60, stamps
        attitudes = link.transport.received[1, mavlink.MAVLINK_MSG_ID_ATTITUDE]
        await link.telemetry(after_ms=last.time_boot_ms + 1000)
        assert 18 <= link.transport.received[1, mavlink.MAVLINK_MSG_ID_ATTITUDE] - attitudes <= 22
        assert link.transport.received[1, mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE] == 0
        assert link.transport.received[1, mavlink.MAVLINK_MSG_ID_VFR_HUD] == 0   # nobody reads it: never on
        await link.arm(timeout_s=60)
        reached = await link.takeoff(8.0, timeout_s=60)
        assert reached.altitude_m >= 7.5
        assert link.custom_mode == 4  # GUIDED

        await link.set_gimbal(30.0)
        await link.wait_until(lambda s: abs(s.gimbal_tilt_deg - 30.0) < 2.0, 20, "gimbal tilt 30")
        ranges = await link.wait_ranges(after_ms=reached.time_boot_ms)
        assert len([r for r in ranges.readings if r.sensor_id < 6]) == 6

        start = await link.telemetry()
        goal = (start.north_m - 6.0, start.east_m + 4.0, -10.0)
        await link.set_position_ned(*goal, yaw_deg=-90.0)
        arrived = await link.wait_until(
            lambda s: s.distance_to(*goal) < 0.5 and yaw_error_deg(s.yaw_deg, -90.0) < 5.0, 60, "goal")
        flown_s = (arrived.time_boot_ms - start.time_boot_ms) / 1000.0
        assert 1.4 < flown_s < 20.0, flown_s

        await link.land(timeout_s=90)
        return flown_s
    finally:
        await link.close()


def test_ardupilot_link_flies_a_flight_sim_vehicle_in_ardupilot_flavour(tmp_path):
    with flight_sim(tmp_path, "--vehicles", "1", "--flavour", "ardupilot", base_port=BASE + 2,
                    listen_port=LISTEN + 2, speed=SPEED):
        flown_s = asyncio.run(_fly_ardupilot(BASE + 2))
    print(f"GUIDED move of 7.5 m + yaw to -90 deg: {flown_s:.2f} s on the vehicle's clock")


async def _no_mount(port: int):
    link = open_link("ardupilot", f"udpin://127.0.0.1:{port}", system_id=1)
    await link.connect()
    try:
        assert await link.set_param("MNT1_TYPE", 0) == 0     # Copter SITL's default: no mount
        with pytest.raises(NoGimbal, match="MNT1_TYPE is 0"):
            await link.wait_healthy(60)
        assert not link.armed and link.latest().altitude_m < 0.5
    finally:
        await link.close()


def test_ardupilot_link_finds_a_missing_gimbal_before_arming(tmp_path):
    """Copter SITL has no mount unless MNT1_TYPE says so, and then fails every gimbal command: the link
    says so before arming, not with a failed command 205 after the take-off (issue 21)."""
    with flight_sim(tmp_path, "--vehicles", "1", "--flavour", "ardupilot", base_port=BASE + 3,
                    listen_port=LISTEN + 3, speed=SPEED):
        asyncio.run(_no_mount(BASE + 3))
