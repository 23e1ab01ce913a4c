"""PX4 flavour: COMPONENT_ARM_DISARM, NAV_TAKEOFF at MIS_TAKEOFF_ALT and NAV_LAND (as MAVSDK's action
plugin sends them, on the link's own command protocol), OFFBOARD for position + yaw.

PX4's offboard rule: setpoints must already stream (faster than 2 Hz, for about a second) before
OFFBOARD is accepted, and must keep streaming or the vehicle fails safe. MAVSDK's offboard plugin
streams at 20 Hz of the *wall* clock, which under a faster-than-real-time simulation is below 2 Hz of
the vehicle's clock. So this link streams SET_POSITION_TARGET_LOCAL_NED itself, one setpoint each
time a telemetry sample shows the vehicle's clock has moved on by ``SETPOINT_PERIOD_MS``: the rate is
then per simulated second whatever the speed-up, and stops when the vehicle's clock stops, as it
should (a paused simulation needs no setpoints; a real autopilot's clock never pauses).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from .link import AutopilotLink, log
from .types import AutopilotError, AutopilotTimeout, Telemetry

PX4_OFFBOARD = 6 << 16            # PX4's custom mode: main mode 6 (OFFBOARD) in bits 16-23
SETPOINT_PERIOD_MS = 50           # 20 Hz of the vehicle's clock, as MAVSDK's offboard plugin
OFFBOARD_PRESTREAM_MS = 1000      # PX4 wants about a second of setpoints before OFFBOARD
TYPE_MASK_POSITION_YAW = 2552     # x, y, z and yaw used; velocity, acceleration and yaw rate ignored
# The agent reads LOCAL_POSITION_NED, ATTITUDE and the gimbal's attitude instead of these.
UNUSED_STREAMS = (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE,
                  mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                  mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, mavlink.MAVLINK_MSG_ID_VFR_HUD,
                  mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_ALTITUDE,
                  mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS, mavlink.MAVLINK_MSG_ID_ODOMETRY)


class Px4Link(AutopilotLink):
    flavour = "px4"
    SPEED_PARAMS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._setpoint: tuple[float, float, float, float] | None = None  # n, e, d (m), yaw (rad)
        self._last_setpoint_ms = -10**9
        self._feed.on_sample.append(self._stream_setpoint)

    async def _after_connect(self) -> None:
        # PX4 streams to a companion link what a ground station shows; these the agent never reads.
        # Stopped on this link only (PX4's intervals are per MAVLink instance): every message costs
        # MAVSDK's parsing in each agent, per simulated second, however fast the simulation runs.
        for message_id in UNUSED_STREAMS:
            try:
                await self.set_message_interval(message_id, 0.0)
            except AutopilotTimeout:
                log.info("autopilot %d: no answer to stopping stream %d; it goes on", self.sysid, message_id)

    def _check_flavour(self) -> None:
        if self.autopilot_type not in (mavlink.MAV_AUTOPILOT_PX4, -1):
            raise AutopilotError(f"{self.url}: the autopilot is MAV_AUTOPILOT {self.autopilot_type}, "
                                 f"not PX4 ({mavlink.MAV_AUTOPILOT_PX4}); choose its flavour (--flavour)")

    def _stream_setpoint(self, sample: Telemetry) -> None:
        if self._setpoint is None or sample.time_boot_ms - self._last_setpoint_ms < SETPOINT_PERIOD_MS:
            return
        self._last_setpoint_ms = sample.time_boot_ms
        self._send_setpoint(sample.time_boot_ms)

    def _send_setpoint(self, stamp_ms: int) -> None:
        n, e, d, yaw = self._setpoint
        self.send_message("SET_POSITION_TARGET_LOCAL_NED", {
            "time_boot_ms": stamp_ms, "coordinate_frame": mavlink.MAV_FRAME_LOCAL_NED,
            "type_mask": TYPE_MASK_POSITION_YAW, "x": n, "y": e, "z": d, "vx": 0.0, "vy": 0.0, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": yaw, "yaw_rate": 0.0})

    async def _wait_estimate(self, timeout_s: float) -> None:
        # The checks of MAVSDK's health (global position, home, armable), made on the messages this link
        # dispatches rather than asked of MAVSDK: its own view is updated on its threads, a moment
        # apart from ours, and a lockstep agent must see the vehicle healthy in the very step it is.
        def healthy() -> bool:
            return (self.sensor_healthy(mavlink.MAV_SYS_STATUS_SENSOR_GPS)
                    and self.sensor_healthy(mavlink.MAV_SYS_STATUS_PREARM_CHECK)
                    and self.home is not None and self.latest() is not None)

        try:
            await self.until_state(healthy, timeout_s, "not healthy (GPS, pre-arm checks, home, local position)")
        except AutopilotTimeout as exc:
            raise AutopilotTimeout(f"{exc} (SYS_STATUS health bits {self._feed.sensors_health:#x} of "
                                   f"{self._feed.sensors_present:#x} present, home {self.home})") from None

    async def _try_arm(self) -> str | None:
        return await self._command_arm()

    async def _command_takeoff(self, altitude_m: float) -> None:
        # PX4 climbs to MIS_TAKEOFF_ALT above home when NAV_TAKEOFF's param7 (an AMSL altitude) is unset.
        await self.set_param("MIS_TAKEOFF_ALT", altitude_m)
        await self.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))

    async def _hover_after_takeoff(self, start: Telemetry, reached: Telemetry, altitude_m: float,
                                   timeout_s: float) -> None:
        yaw = reached.yaw_deg if math.isfinite(reached.yaw_deg) else 0.0
        await self._start_offboard(start.north_m, start.east_m, -altitude_m, yaw, reached, timeout_s)

    async def _start_offboard(self, n: float, e: float, d: float, yaw_deg: float, first: Telemetry,
                              timeout_s: float) -> None:
        self._setpoint = (n, e, d, math.radians(yaw_deg))
        # From ``first`` (the sample that ended the climb), not the newest sample: this runs on the
        # answer to a request, and how many of that step's samples MAVSDK has handed over by then
        # depends on this machine's speed (one sample more put OFFBOARD a step later).
        self._send_setpoint(first.time_boot_ms)
        await self.telemetry(after_ms=first.time_boot_ms + OFFBOARD_PRESTREAM_MS, timeout_s=timeout_s)
        await self.set_mode(PX4_OFFBOARD, main_mode=6, sub_mode=0)

    async def set_position_ned(self, north_m: float, east_m: float, down_m: float, yaw_deg: float) -> None:
        if self._setpoint is None:
            raise AutopilotError("set_position_ned before takeoff: PX4 has no offboard stream yet")
        self._setpoint = (float(north_m), float(east_m), float(down_m), math.radians(yaw_deg))
        # At once, not at the next sample: the move starts at the stamp the agent acts on.
        now = self.latest()
        self._send_setpoint(now.time_boot_ms if now else 0)

    async def land(self, timeout_s: float = 120.0) -> None:
        self._setpoint = None
        start = self.latest()
        # Unset yaw and position: land where it is, facing as it does.
        await self.command_long(mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, *([math.nan] * 4))
        await self.wait_until(lambda s: s.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND or not s.armed,
                              timeout_s, "landed", after_ms=start.time_boot_ms if start else None)
